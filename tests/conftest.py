import os

import jax
import pytest

import railjax

# One compilation cache for the whole suite: its workers and the command-line processes it starts
# (they read RAILJAX_CACHE_DIR) load each other's compiled programs instead of compiling them
# again, which is most of the suite's time. A fresh clone starts with an empty one.
CACHE_DIR = os.environ.setdefault(
    "RAILJAX_CACHE_DIR", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".cache", "xla")
)
# The suite's programs are compiled once each and run for moments: XLA's fast-compile settings
# (railjax.runtime.FAST_COMPILE_FLAGS) halve the compilations that are most of its time, for
# results equal to rounding. Through the environment, so that the command lines, notebooks and
# scripts it starts compile the same way (and share the cache's entries).
os.environ.setdefault("RAILJAX_COMPILE_MODE", "fast")
# Before any JAX computation: float64, two CPU devices so that the sharded paths run, the cache.
railjax.configure(host_devices=2, cache_dir=CACHE_DIR)
# Notebooks executed by the suite run at reduced size.
os.environ.setdefault("RAILJAX_SMALL", "1")


# Files whose tests are independent runs (a script, a notebook, a command each): their tests are
# spread over the workers one by one. Every other file stays on one worker (its module fixtures
# are computed once). Balances the two workers; the compilation cache shares what both compile.
SPREAD = {
    "test_benchmarks.py",
    "test_notebooks.py",
    "test_cli_simulate.py",
    "test_bad_inputs.py",
    "test_distributed.py",
    "test_exponential.py",
    "test_readme.py",
    "test_layout.py",
}


# Independent runs inside a grouped file, spread one by one too (each a command of seconds).
SPREAD_TESTS = {
    "test_the_quick_command_lines_in_the_docs_run_as_printed",
    # test_stability.py's runs with programs of their own (the rest shares its fixtures').
    "test_tune_takes_the_stability_term_with_a_passing_gradient_check",
    "test_en14363_view_finds_the_speed_where_the_instability_rms_exceeds_its_limit",
    "test_ctrl_c_during_the_runs_ends_with_130_and_no_figure",
    "test_a_cycle_that_grows_from_zero_is_supercritical",
}


# Independent runs that repeat a file's problem at the same sizes: run on that file's worker after
# it, they load its compiled programs from the cache instead of compiling them beside it.
AFTER = {
    "test_notebook_runs[04_identify_paper_parameters.ipynb]": "test_identify.py",
    "test_notebook_runs[05_running_stability.ipynb]": "test_stability.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.name in AFTER:
            item.add_marker(pytest.mark.xdist_group(AFTER[item.name]))
        elif (
            item.path.name not in SPREAD and getattr(item, "originalname", None) not in SPREAD_TESTS
        ):
            item.add_marker(pytest.mark.xdist_group(item.path.name))


@pytest.fixture(scope="session")
def params():
    """The reference car (preset dumitriu2016), shared by the test modules."""
    return railjax.load_preset("dumitriu2016")


@pytest.fixture(scope="session")
def patch(params):
    """Contact patch and Kalker coefficients of the reference car."""
    from railjax.model.creep import contact_patch

    return jax.jit(contact_patch)(params)


@pytest.fixture
def no_work(monkeypatch):
    """Replace every stage that would allocate or compile by one that fails the test."""
    import scipy.interpolate

    import railjax.model.track
    import railjax.solve.sweep
    import railjax.studies.paper.study
    import railjax.studies.tune

    def boom(*args, **kwargs):
        raise AssertionError("the guard should have refused before this stage")

    for module, name in [
        (railjax.model.track, "_grid_sizes"),
        (scipy.interpolate, "CubicSpline"),
        (railjax.solve.sweep, "run_chunks"),
        (railjax.solve.simulate, "_integrate_jit"),
        (railjax.solve.simulate, "_many_jit"),
        (railjax.studies.tune, "minimise"),
        (railjax.studies.paper.study, "reference_sweep"),
    ]:
        monkeypatch.setattr(module, name, boom)
