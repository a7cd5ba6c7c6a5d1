"""README's gradient snippet runs as printed: Monte Carlo gradient vs central differences (1e-5)."""

import re
from pathlib import Path

import jax
import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _block_after(heading: str) -> str:
    text = README.read_text()
    section = text[text.index(heading) :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_readme_gradient_snippet_runs_and_matches_finite_differences():
    code = _block_after("### The differentiable core")
    assert "jax.grad" in code and "sweep_members" in code  # the snippet the README shows
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)  # noqa: S102 (its assert: g vs FD 1e-5)
    g, c, mean_rms = namespace["g"], namespace["c"], namespace["mean_rms"]
    assert g != 0.0
    # Forward mode differentiates the same program: it agrees with reverse mode to round-off.
    _, forward = jax.jit(lambda x: jax.jvp(mean_rms, (x,), (1.0,)))(c)
    assert float(forward) == pytest.approx(float(g), rel=1e-10)
