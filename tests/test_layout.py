"""The package's architecture, checked: layers, no import cycle, no private cross-module import.

The layers, bottom to top (README, "Layout"): ``common`` < ``model`` < ``analysis`` < ``solve`` <
``io`` < ``studies`` < ``runtime`` (``configure``) < ``cli`` < the facade (``railjax/__init__.py``).
A module imports only from its own layer or those below; these tests read the imports from the
source (module level and inside functions alike), so a new upward import or cycle fails here.
"""

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import railjax

ROOT = Path(railjax.__file__).resolve().parent
LAYERS = ["common", "model", "analysis", "solve", "io", "studies", "runtime", "cli", "__init__"]
MAX_MODULE_LINES = 620  # "no module over ~600 lines"


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


def _layer(module: str) -> int:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    if top == "__main__":
        top = "cli"
    return LAYERS.index(top)


def _imports(path: Path, module: str):
    """(imported module, [names], line) for every railjax import in the file."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, target] if target else base)
            if target.startswith("railjax"):
                yield target, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("railjax"):
                    yield alias.name, [], node.lineno


def _resolve(target: str, name: str) -> str:
    """``from target import name``: the module it names when ``name`` is a submodule."""
    sub = f"{target}.{name}"
    as_path = ROOT.parent / Path(*sub.split("."))
    return sub if as_path.with_suffix(".py").exists() or as_path.is_dir() else target


def test_no_module_imports_from_a_layer_above_it():
    upward = []
    for module, path in _modules():
        for target, names, line in _imports(path, module):
            for dest in {_resolve(target, n) for n in names} or {target}:
                if dest == "railjax" and names == ["__version__"]:
                    continue  # the version string, defined without imports
                if _layer(dest) > _layer(module):
                    upward.append(f"{module}:{line} imports {dest}")
    assert not upward, "\n".join(upward)


def test_no_private_name_is_imported_across_modules():
    private = []
    for module, path in _modules():
        for target, names, line in _imports(path, module):
            for n in names:
                if n.startswith("_") and n != "__version__":
                    private.append(f"{module}:{line} imports {target}.{n}")
            if any(part.startswith("_") for part in target.split(".")[1:]):
                private.append(f"{module}:{line} imports the private module {target}")
    assert not private, "\n".join(private)


def test_module_level_imports_have_no_cycle():
    graph: dict[str, set[str]] = {}
    for module, path in _modules():
        deps = graph.setdefault(module, set())
        for node in ast.parse(path.read_text()).body:  # module level: what runs on import
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("railjax"):
                deps.update(_resolve(node.module, a.name) for a in node.names)
    deps_of = {m: {d for d in ds if d in graph and d != m} for m, ds in graph.items()}
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for d in deps_of[m]:
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, m, d]))
            if d not in state:
                visit(d, [*stack, m])
        state[m] = 2

    for m in sorted(deps_of):
        if m not in state:
            visit(m, [])


def test_no_module_is_over_about_600_lines():
    long = {
        m: n for m, p in _modules() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long, long


# Imported names provided by another declared distribution.
PROVIDED_BY = {"jaxlib": "jax"}


def test_every_third_party_import_is_a_declared_dependency():
    # Any import (module level or inside a function) outside the standard library must be
    # installed with the package, not only with the test extra.
    pyproject = tomllib.loads((ROOT.parent / "pyproject.toml").read_text())
    declared = {re.split(r"[<>=!~\[; ]", d, maxsplit=1)[0].lower()
                for d in pyproject["project"]["dependencies"]}  # fmt: skip
    missing = []
    for module, path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                tops = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                tops = [(node.module or "").split(".")[0]]
            else:
                continue
            for top in tops:
                if top in sys.stdlib_module_names or top == "railjax":
                    continue
                if PROVIDED_BY.get(top, top).lower() not in declared:
                    missing.append(f"{module}:{node.lineno} imports {top}")
    assert not missing, "\n".join(missing)


@pytest.mark.parametrize("name", sorted(railjax.__all__))
def test_every_facade_name_resolves(name):
    assert getattr(railjax, name) is not None


def test_facade_runs_are_callables_of_the_documented_names():
    for name in ("simulate", "sweep", "modes", "critical_speed", "tune", "identify",
                 "load_preset", "configure"):  # fmt: skip
        assert callable(getattr(railjax, name)), name


def test_unknown_facade_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'engine'"):
        railjax.engine  # noqa: B018 (the old flat module is gone)


def test_python_dash_m_railjax_is_the_cli():
    out = subprocess.run([sys.executable, "-m", "railjax", "--version"], capture_output=True,
                         text=True, check=True)  # fmt: skip
    assert out.stdout.strip() == f"railjax {railjax.__version__}"


def test_importing_the_facade_and_the_cli_does_not_import_jax():
    code = "import sys, railjax, railjax.cli; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
