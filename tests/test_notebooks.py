"""The notebooks are committed with their outputs and run end to end at reduced size
(RAILJAX_SMALL=1), without errors."""

from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

# What each notebook must print: its key results were computed.
EXPECTED = {
    "02_parameter_study.ipynb": ("lowest worst-point rms", "0 diverged"),
    "03_damper_tuning.ipynb": ("relative error", "held-out objective lowered", "fresh seeds"),
    "05_running_stability.ipynb": (
        "non-linear critical speed",
        "bifurcation subcritical",
        "hunting dies at",
        "the orbit held down to",
    ),
    "04_identify_paper_parameters.ipynb": (
        "Jacobian vs central differences",
        "relative standard error of",
        "shipped identified preset",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_runs(name, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    # Committed with its outputs (notebooks/execute.py --small), which show the key results;
    # then run again from scratch.
    assert all(c.get("execution_count") for c in code), "commit the notebook with its outputs"
    committed = "".join(o.get("text", "") for c in code for o in c.outputs)
    assert all(expected in committed for expected in EXPECTED[name])
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    for cell in code:
        cell.outputs, cell.execution_count = [], None
    monkeypatch.setenv("RAILJAX_SMALL", "1")  # the kernel inherits the environment
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors, errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    for expected in EXPECTED[name]:
        assert expected in text, expected
