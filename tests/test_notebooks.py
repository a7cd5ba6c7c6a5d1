"""The parameter-study notebook runs end to end at reduced size (RAILJAX_SMALL=1), no errors."""

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "02_parameter_study.ipynb"


@pytest.mark.slow
def test_parameter_study_notebook_runs(tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:  # committed without outputs
        if cell.cell_type == "code":
            assert not cell.get("outputs") and cell.get("execution_count") is None
    monkeypatch.setenv("RAILJAX_SMALL", "1")  # the kernel inherits the environment
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "lowest worst-point rms" in text and "0 diverged" in text
