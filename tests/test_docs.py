"""The docs as a user reads them: README and docs/ examples run as printed, links resolve, and
nothing cites a document outside the repository."""

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
# A citation of a document that is not in the repository (the specification the code was written
# from): "spec model.md", "spec `contact.md` §4", "(spec §2)", "the specification".
OUTSIDE = re.compile(r"\bspec[ `]+[a-z_-]+\.md|\bspec §|[Tt]he specification\b")


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


def _check_shape_comments(code: str, namespace: dict) -> int:
    """Lines ``expr.shape  # ... = (a, b, ...)``: the shape the text promises is the shape."""
    checked = 0
    for line in code.splitlines():
        m = re.match(r"^(\S+\.shape)\s+#.*= (\([\d, ]+\))\s*$", line)
        if m:
            assert eval(m.group(1), namespace) == eval(m.group(2)), line  # noqa: S307
            checked += 1
    return checked


def test_readme_example_runs_as_printed():
    (code,) = _python_blocks(README)  # README's one Python example, through the facade
    assert "import railjax" in code and "railjax.sweep" in code
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)  # noqa: S102
    assert _check_shape_comments(code, namespace) == 1
    assert np.all(np.isfinite(namespace["res"].metrics.acc_rms))


@pytest.mark.slow
def test_api_guide_first_example_runs_as_printed():
    code = _python_blocks(DOCS / "api.md")[0]
    namespace: dict = {}
    exec(compile(code, str(DOCS / "api.md"), "exec"), namespace)  # noqa: S102
    assert _check_shape_comments(code, namespace) == 1
    assert namespace["run"].metrics.acc_rms.shape == (3,)


def test_every_docs_page_is_linked_from_readme_and_links_resolve():
    text = README.read_text()
    for page in PAGES:
        assert f"docs/{page.name}" in text, f"README does not link {page.name}"
    for path in [README, *PAGES]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text()):
            if "://" in target:
                continue
            assert (path.parent / target).exists(), f"{path.name}: broken link {target}"


def test_readme_is_an_overview():
    lines = README.read_text().splitlines()
    assert len(lines) < 200 and max(map(len, lines)) <= 200


def test_nothing_cites_a_document_outside_the_repository():
    package, notebooks = ROOT / "railjax", ROOT / "notebooks"
    files = [README, *PAGES, *package.rglob("*.py"), *package.rglob("*.json"),
             *(ROOT / "benchmarks").rglob("*.py"), *notebooks.glob("*.ipynb")]  # fmt: skip
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
            for p in files for i, line in enumerate(p.read_text().splitlines(), 1)
            if OUTSIDE.search(line)]  # fmt: skip
    assert hits == [], "\n".join(hits)
