"""README's gradient snippet runs as printed (its own assert compares with finite differences)."""

import re
from pathlib import Path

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
    exec(compile(code, str(README), "exec"), namespace)  # noqa: S102
    assert namespace["g"] != 0.0
