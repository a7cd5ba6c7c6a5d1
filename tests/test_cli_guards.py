"""Refusals that come before any work: unwritable outputs, oversized --vary grids, repeated --set.

Every case ends with one ``railjax: error: ...`` line, exit status 2, nothing on stdout and
nothing written, and JAX traces nothing (``tracing.traces``): the refusal comes before the first
compilation, so the whole file runs in seconds.
"""

import os
import time
from pathlib import Path

import pytest
from tracing import traces

from railjax.cli import main
from railjax.common.safeio import check_writable

TINY = ["simulate", "--speed-kmh", "100", "--seeds", "2", "--length-m", "50", "--no-progress"]
ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0


def refused(capsys, argv, *, eager_ok: bool = False) -> str:
    """Run the CLI in-process; assert one error line, exit 2, no trace; return the line.

    ``eager_ok``: JAX may have run single operations (the default step of a car is computed
    eagerly), but no jitted function of the job.
    """
    t0 = time.perf_counter()
    with traces() as traced:
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's own errors
            rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2, (rc, err)
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("railjax: error: "), err
    if eager_ok:
        traced = [name for name in traced if name.startswith("_") or name == "prepare"]
    assert traced == [], f"JAX traced {traced} before the refusal"
    assert time.perf_counter() - t0 < 10.0
    return lines[0]


# --- output locations proven writable: a temporary created and removed there -------------------

# (command line with OUT standing for the output path; the kind of output: file or directory)
OUTPUTS = [
    (["track", "--out", "OUT.csv"], "file"),
    (["track", "--plot", "OUT.png"], "file"),
    (["modes", "--plot", "OUT.png"], "file"),
    ([*TINY, "--out", "OUT.nc"], "file"),
    ([*TINY, "--plot", "OUT"], "dir"),
    (["paper", "--out", "OUT"], "dir"),
    (["tune", "--out", "OUT.json"], "file"),
    (["tune", "--plot", "OUT.png"], "file"),
    (["identify", "--out", "OUT.json"], "file"),
    (["identify", "--plot", "OUT.png"], "file"),
]
IDS = [f"{a[0]}-{a[-2]}" for a, _ in OUTPUTS]


def _argv(argv, out: Path):
    return [str(out) + a[3:] if a.startswith("OUT") else a for a in argv]


@pytest.mark.parametrize("argv, kind", OUTPUTS, ids=IDS)
def test_an_output_under_proc_is_refused_before_any_work(capsys, no_work, argv, kind):
    # /proc takes no new file, whatever the permission bits say (root passes os.access there):
    # only the probe finds out. A file goes straight into /proc, a directory would be made there.
    out = Path("/proc/railjax-test") if kind == "dir" else Path("/proc/railjax-test-out")
    if not Path("/proc/self").exists():
        pytest.skip("no /proc on this system")
    line = refused(capsys, _argv(argv, out))
    assert "cannot write" in line and "/proc" in line, line
    assert ("not a writable directory" if kind == "dir" else "is not writable") in line, line


@pytest.mark.skipif(ROOT_USER, reason="chmod does not stop root from writing")
@pytest.mark.parametrize("argv, kind", OUTPUTS, ids=IDS)
def test_an_output_in_a_read_only_directory_is_refused(tmp_path, capsys, no_work, argv, kind):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        line = refused(capsys, _argv(argv, ro / "out"))
        assert "cannot write" in line and str(ro) in line, line
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o700)


@pytest.mark.skipif(ROOT_USER, reason="chmod does not stop root from writing")
@pytest.mark.parametrize("command", ["simulate", "paper"])
def test_a_read_only_checkpoint_is_refused_before_resuming(tmp_path, capsys, no_work, command):
    out = tmp_path / ("r.nc" if command == "simulate" else "report")
    ckpt = tmp_path / "r.nc.checkpoint" if command == "simulate" else out / "checkpoint"
    ckpt.mkdir(parents=True)
    ckpt.chmod(0o500)
    argv = TINY if command == "simulate" else ["paper", "--no-figures"]
    try:
        line = refused(capsys, [*argv, "--out", out, "--resume"])
        assert f"cannot write in --checkpoint {ckpt}" in line, line
        assert not (tmp_path / "r.nc").exists()
    finally:
        ckpt.chmod(0o700)


def test_check_writable_leaves_nothing_and_says_why(tmp_path):
    (tmp_path / "file").write_text("x")
    assert check_writable(tmp_path / "a.nc") == tmp_path
    assert check_writable(tmp_path / "new" / "figs", directory=True) == tmp_path
    assert check_writable(tmp_path, directory=True) == tmp_path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    with pytest.raises(IsADirectoryError):
        check_writable(tmp_path)
    with pytest.raises(FileNotFoundError):
        check_writable(tmp_path / "missing" / "a.nc")
    with pytest.raises(NotADirectoryError):
        check_writable(tmp_path / "file" / "figs", directory=True)
    with pytest.raises(OSError) as err:
        check_writable("/proc/railjax-test-out.nc")
    assert err.value.filename == "/proc"


# --- an oversized --vary grid is refused from its size, before any set is built ----------------

HUGE_GRID = ["--vary", "c_yc=1e3:1e5:100000", "--vary", "conicity=0.1:0.3:100000"]  # 1e10 sets


@pytest.mark.parametrize(
    "argv, reasons",
    [
        ([*TINY, *HUGE_GRID], ["sweep needs about", "parameter sets", "1e+10 parameter sets",
                               "use fewer --vary values (the grid has 10000000000 sets)"]),
        (["modes", *HUGE_GRID], ["modal analysis of the parameter sets needs about",
                                 "1e+10 parameter sets", "use fewer --vary values"]),
        (["modes", "--vary", "c_yc=1e3:1e5:4", "--vary", "conicity=0.1:0.3:1000",
          "--max-memory-gb", "0.01"], ["4e+03 parameter sets", "limit of 0.01 GB (set by "
                                       "--max-memory-gb)"]),
        ([*TINY, "--vary", "c_yc=1:2:1000000000000"],  # one axis: refused before its values
         ["parameter grid needs about", "1e+12 parameter sets", "use fewer --vary values"]),
    ],
    ids=["simulate", "modes", "modes-limit", "one-axis"],
)  # fmt: skip
def test_an_oversized_vary_grid_is_refused_before_it_is_built(capsys, no_work, monkeypatch, argv,
                                                              reasons):  # fmt: skip
    import railjax.model.vary

    def boom(*args, **kwargs):
        raise AssertionError("the sets were built before the guard")

    monkeypatch.setattr(railjax.model.vary, "parameter_sets", boom)
    monkeypatch.setattr(railjax.model.vary, "stack_sets", boom)
    line = refused(capsys, argv, eager_ok=True)
    for reason in reasons:
        assert reason in line, (reason, line)


def test_an_oversized_vary_grid_is_refused_through_the_api(params, no_work):
    import numpy as np

    import railjax
    from railjax.analysis.critical_speed import critical_speed_map

    grid = {"c_yc": np.linspace(1e3, 1e5, 100000), "conicity": np.linspace(0.1, 0.3, 100000)}
    t0 = time.perf_counter()
    with pytest.raises(railjax.ResourceError, match="parameter grid needs about .* vary fewer"):
        railjax.sweep(params, speeds_kmh=[100.0], vary=grid, n_seeds=2, length_m=20.0)
    with pytest.raises(railjax.ResourceError, match="^modal analysis of the parameter sets"):
        critical_speed_map(params, grid)
    assert time.perf_counter() - t0 < 5.0
    # Sets that fit, but whose sweep does not: refused before they are validated and prepared.
    with railjax.common.resources.limits(max_memory_gb=0.05):
        with pytest.raises(railjax.ResourceError, match="sweep needs .*, 400 parameter sets"):
            railjax.sweep(params, speeds_kmh=[100.0], vary={"c_yc": np.linspace(1e3, 1e5, 400)},
                          n_seeds=1000, length_m=20.0)  # fmt: skip


# --- a parameter given twice in --set is refused, naming it ------------------------------------


@pytest.mark.parametrize(
    "command", [TINY, ["modes"], ["tune"], ["identify"], ["paper"]], ids=lambda c: c[0]
)  # railjax track takes no vehicle parameters
def test_a_repeated_set_is_refused(capsys, no_work, command):
    line = refused(capsys, [*command, "--set", "c_yc=20e3", "--set", "conicity=0.2",
                            "--set", "c_yc=30e3"], eager_ok=True)  # fmt: skip
    assert line.endswith("--set c_yc given twice (20e3 and 30e3): give each parameter once"), line
