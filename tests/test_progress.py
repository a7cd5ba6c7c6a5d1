"""Progress on stderr: a bar on a terminal, timed lines in a log, nothing when off or automatic."""

import re
import time

import pytest

from railjax.common import progress as progress_mod
from railjax.common import resources
from railjax.common.errors import ConfigError


def test_lines_in_a_log_say_stage_done_total_elapsed_and_remaining(capsys, monkeypatch):
    monkeypatch.setattr(progress_mod, "LINE_INTERVAL_S", 0.05)
    with progress_mod.progress_bar(True, total=4, unit="run", desc="sweep") as bar:
        bar.update(1)
        time.sleep(0.3)  # several intervals with one of four runs done
        bar.update(3)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and lines[0] == "sweep: 4 runs to do"
    middle = [line for line in lines if "left" in line]
    assert middle, lines
    assert re.fullmatch(r"sweep: 1/4 runs, \d+s, about \d+s left", middle[0]), middle[0]
    assert re.fullmatch(r"sweep: 4/4 runs, \d+s", lines[-1]), lines[-1]


def test_automatic_progress_is_silent_in_a_log_and_off_is_off(capsys):
    for enabled in (None, False):
        with progress_mod.progress_bar(enabled, total=2, unit="step", desc="tune") as bar:
            bar.update(2)
            bar.write("not shown")
    assert capsys.readouterr().err == ""


def test_the_lines_thread_stops_when_the_block_fails(capsys):
    with pytest.raises(RuntimeError), progress_mod.progress_bar(True, total=2, unit="it", desc="x"):
        raise RuntimeError
    assert capsys.readouterr().err.splitlines()[-1].startswith("x: 0/2 its")


@pytest.mark.parametrize("value", ["yes", 1, 0.0])
def test_progress_switch_is_checked(value):
    with pytest.raises(ConfigError, match="progress must be True, False or None"):
        progress_mod.check_progress(value)


def test_a_long_command_line_job_prints_the_guard_estimate_first(capsys):
    est = resources.Estimate("sweep", {"state": 2e9}, total_steps=10**11)
    with resources.limits(cli=True):
        resources.check(est)
        resources.check(est)  # the driver checks again what the command checked: said once
    err = capsys.readouterr().err
    assert err.startswith("railjax: sweep: about 2 GB") and "1e+11 trajectory-steps" in err
    assert len(err.splitlines()) == 1
    resources.check(est)  # from Python: the estimate is not printed
    with resources.limits(cli=True):
        resources.check(resources.Estimate("sweep", {"state": 1.0}, total_steps=10))  # short
    assert capsys.readouterr().err == ""
