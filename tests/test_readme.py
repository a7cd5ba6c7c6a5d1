"""The gradient snippet of docs/api.md ("The differentiable core", moved there from README) runs as
printed: Monte Carlo gradient vs central differences (1e-5)."""

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
API_DOC = ROOT / "docs" / "api.md"  # the Python API guide, where the snippet lives


def _block_after(heading: str, path: Path = README) -> str:
    text = path.read_text()
    section = text[text.index(heading) :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_readme_gradient_snippet_runs_and_matches_finite_differences():
    code = _block_after("### The differentiable core", API_DOC)
    # The snippet docs/api.md shows: a user's reduction through the facade's member_objective.
    assert "railjax.member_objective" in code and "value_and_grad" in code
    namespace: dict = {}
    exec(compile(code, str(API_DOC), "exec"), namespace)  # noqa: S102 (its assert: g vs FD 1e-5)
    g, objective, z, members = (namespace[k] for k in ("g", "objective", "z", "members"))
    assert np.all(np.asarray(g) != 0.0)
    fd = np.asarray(namespace["fd"], dtype=float)
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5, atol=0)  # the snippet's check
    # Reverse mode differentiates the same program: it agrees with forward mode to round-off.
    _, reverse = objective.value_and_grad(z, members, mode="reverse")
    np.testing.assert_allclose(np.asarray(reverse), np.asarray(g), rtol=1e-10, atol=0)
