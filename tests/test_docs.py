"""The docs as a user reads them: README and docs/ examples run as printed, links resolve, and
nothing cites a document outside the repository."""

import dataclasses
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


# Placeholders the command lines use, each replaced by a value of its kind before parsing.
PLACEHOLDERS = {"$i": "0", "HOST:PORT": "host0:12345", "NAME=VALUE": "conicity=0.2",
                "NAME=LO:HI": "conicity=0.1:0.3", "LMIN:LMAX": "1:120", "DIR": "out",
                "N": "2", "L": "100", "P": "dumitriu2016", "I": "0", "S": "1.0",
                "LO:HI:N": "180:280:21"}  # fmt: skip


def _shell_commands(path: Path) -> list[str]:
    """The ``railjax ...`` command lines of a page's shell blocks, continuation lines joined."""
    commands = []
    for block in re.findall(r"```(?:bash|sh|console)\n(.*?)```", path.read_text(), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("#")[0].split("&&"):
                m = re.search(r"(?:^|\s|/)railjax (.*)$", part.strip())
                if m and not part.strip().startswith("#"):
                    commands.append(m.group(1))
    return commands


def _argv_variants(command: str) -> list[list[str]]:
    """The command without its ``[optional]`` parts and with them (first of ``a | b``)."""
    bare = re.sub(r"\[[^\]]*\]", " ", command)
    full = re.sub(r"\[([^\]|]*)(?:\|[^\]]*)?\]", r" \1 ", command)
    out = []
    for text in (bare, full):
        argv = [PLACEHOLDERS.get(t, t) for t in text.split() if t != "..."]
        out.append(argv)
    return out


def test_every_command_line_in_the_docs_parses():
    # The shell blocks are checked against the command line's own parser (flags, choices and
    # value types), not run: they are minutes-long jobs (timed in docs/getting-started.md).
    from railjax.cli import COMMANDS, build_parser
    from railjax.cli.common import CliError

    parser = build_parser()
    checked = 0
    for path in [README, *PAGES]:
        for command in _shell_commands(path):
            if command.split()[0] not in COMMANDS:
                continue
            for argv in _argv_variants(command):
                try:
                    parser.parse_args(argv)
                except (CliError, SystemExit) as exc:
                    pytest.fail(f"{path.name}: railjax {' '.join(argv)}: {exc}")
                checked += 1
    assert checked >= 30


# The command lines the docs print that run in seconds, run here exactly as printed (optional
# parts included). The others are jobs of minutes to hours at their printed sizes: each runs at
# reduced size in its command's tests, and all are parsed above.
AS_PRINTED = {
    "track --quality QN2 --vmax-kmh 200 --length-m 2000 --seed 7 [--out a.csv] [--plot a.png]":
        ["a.csv", "a.png"],
    "modes --speed-kmh 100 200 [--set conicity=0.2] [--plot campbell.png]": ["campbell.png"],
    "simulate --speed-kmh 200 --seeds 4 --length-m 200 --json": [],
}  # fmt: skip


@pytest.mark.parametrize("command", list(AS_PRINTED))
def test_the_quick_command_lines_in_the_docs_run_as_printed(command, tmp_path, monkeypatch, capsys):
    import json

    from railjax.cli import main

    printed = {" ".join(c.split()) for p in [README, *PAGES] for c in _shell_commands(p)}
    assert command in printed, command
    monkeypatch.chdir(tmp_path)
    argv = _argv_variants(command)[1]
    assert main(argv) == 0, command
    out = capsys.readouterr().out
    if "--json" in argv:
        assert json.loads(out)["runs"][0]["n_seeds"] == 4
    for name in AS_PRINTED[command]:
        assert (tmp_path / name).stat().st_size > 1000, name


def _calls(code: str):
    """``railjax.NAME(...)`` calls of a code block: (name, positional count, keyword names)."""
    import ast

    for node in ast.walk(ast.parse(code)):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)  # fmt: skip
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "railjax"
        ):
            yield node.func.attr, len(node.args), [k.arg for k in node.keywords]


def test_the_api_guide_examples_at_their_printed_sizes_call_the_api_as_it_is():
    # Tuning, identification, the stability study and the multi-host sweep take from a minute
    # to hours at the sizes printed; each runs as printed at reduced size (test_tune.py,
    # test_identify.py: their modules' problems; test_identify_geometry.py: the grid search;
    # test_stability.py: brute force, ramp and continuation; test_distributed.py: over two
    # processes). Here the text as printed, sizes
    # included, is checked against the API: every name imported, every keyword passed.
    import importlib
    import inspect

    import railjax

    SETTINGS_OF = {"tuning_problem": railjax.RunConfig, "member_objective": railjax.RunConfig,
                   "identify": railjax.IdentifySettings,
                   "identify_geometry": railjax.IdentifySettings}  # fmt: skip
    blocks = _python_blocks(DOCS / "api.md")[2:]
    assert len(blocks) == 5
    bound = 0
    for code in blocks:
        for module, names in re.findall(r"^from (railjax[\w.]*) import (.+)$", code, re.M):
            mod = importlib.import_module(module)
            for name in names.split(","):
                assert hasattr(mod, name.strip()), f"{module}.{name.strip()}"
        for name, n_args, keywords in _calls(code):
            signature = inspect.signature(getattr(railjax, name))
            signature.bind(*range(n_args), **dict.fromkeys(keywords))
            # What a **settings catch-all takes must be a field of the object it stands for.
            loose = set(keywords) - set(signature.parameters)
            if loose and name == "with_values":  # parameter names, SI
                from railjax.model.names import UNITS

                assert loose <= set(UNITS), f"railjax.with_values: {sorted(loose - set(UNITS))}"
            elif loose:
                fields = {f.name for f in dataclasses.fields(SETTINGS_OF[name])}
                assert loose <= fields, f"railjax.{name}: {sorted(loose - fields)}"
            bound += 1
    assert bound >= 6
