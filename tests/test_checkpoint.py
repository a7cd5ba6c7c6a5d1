"""Checkpointed sweeps through the API: resumed results are bitwise those of one uninterrupted run.

(The command line, killed with SIGKILL and resumed, is in tests/test_interrupts.py.)
"""

import jax
import numpy as np
import pytest

from railjax.common import errors
from railjax.model.options import ModelOptions
from railjax.model.params import with_values
from railjax.model.trackspec import TrackSpec
from railjax.solve import chunking, simulate
from railjax.solve.checkpoint import CheckpointMismatch, SweepCheckpoint
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import sweep

# The light linear-Kalker model, metrics only: the checkpoint is beside the physics. Six members
# in chunks of 2 (chunk_size 1 rounded up to the 2 devices of conftest): three chunks.
KW = dict(
    speeds_kmh=[100.0],
    n_seeds=6,
    config=RunConfig(
        length_m=40.0,
        lead_in_m=20.0,
        options=ModelOptions(creep_law="kalker", normal_load_passes=0),
    ),
    track=TrackSpec(taper_m=10.0),
    chunk_size=1,
)
N_CHUNKS = 3


def _bitwise_equal(a, b) -> bool:
    la, ta = jax.tree_util.tree_flatten((a.metrics, a.series))
    lb, tb = jax.tree_util.tree_flatten((b.metrics, b.series))
    return ta == tb and all(
        x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in zip(la, lb, strict=True)
    )


@pytest.fixture(scope="module")
def reference(params):
    return sweep(params, **KW)


@pytest.fixture
def count_chunks(monkeypatch):
    """Counts the compiled chunk calls of the sweeps that follow."""
    calls = []
    original = simulate.sweep_chunk

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(chunking, "sweep_chunk", counted)
    return calls


def _interrupt_after(monkeypatch, n_saved: int) -> None:
    """The next sweep stops (KeyboardInterrupt) once ``n_saved`` chunks are on disk."""
    original = SweepCheckpoint.save

    def save(self, index, leaves):
        original(self, index, leaves)
        if len(self.done()) >= n_saved:
            raise KeyboardInterrupt

    monkeypatch.setattr(SweepCheckpoint, "save", save)


def test_interrupted_sweep_resumes_bitwise(params, reference, tmp_path, monkeypatch, count_chunks):
    ck = tmp_path / "ck"
    with monkeypatch.context() as m:
        _interrupt_after(m, 2)
        with pytest.raises(KeyboardInterrupt):
            sweep(params, checkpoint=ck, **KW)
    assert sorted(p.name for p in ck.iterdir()) == [
        "chunk-000000.npz",
        "chunk-000001.npz",
        "manifest.json",
    ]
    count_chunks.clear()
    resumed = sweep(params, checkpoint=ck, keep_checkpoint=True, **KW)
    assert len(count_chunks) == 1  # only the missing chunk was computed
    assert _bitwise_equal(resumed, reference)
    assert resumed.settings == reference.settings
    assert len(list(ck.glob("chunk-*.npz"))) == N_CHUNKS
    # Every chunk on disk: nothing runs (the outputs' structure comes from jax.eval_shape).
    count_chunks.clear()
    again = sweep(params, checkpoint=ck, **KW)
    assert count_chunks == [] and _bitwise_equal(again, reference)
    assert not ck.exists()  # deleted on return without keep_checkpoint


def test_unreadable_chunk_is_recomputed(params, reference, tmp_path, count_chunks):
    ck = tmp_path / "ck"
    sweep(params, checkpoint=ck, keep_checkpoint=True, **KW)
    (ck / "chunk-000001.npz").write_bytes(b"PK\x03\x04 not a whole zip")
    count_chunks.clear()
    res = sweep(params, checkpoint=ck, **KW)
    assert len(count_chunks) == 1 and _bitwise_equal(res, reference)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"seed0": 1}, "seed0: 0 there, 1 here"),
        ({"n_seeds": 4}, "n_seeds: 6 there, 4 here"),
        ({"chunk_size": 4}, "chunk: 2 there, 4 here"),
        ({"params": {"c_yc": 20e3}}, "parameter values"),
    ],
)
def test_checkpoint_of_another_sweep_is_refused(params, tmp_path, monkeypatch, change, named):
    ck = tmp_path / "ck"
    with monkeypatch.context() as m:
        _interrupt_after(m, 1)
        with pytest.raises(KeyboardInterrupt):
            sweep(params, checkpoint=ck, **KW)
    before = sorted(p.name for p in ck.iterdir())
    kw = {**KW, **{k: v for k, v in change.items() if k != "params"}}
    p = with_values(params, **change.get("params", {}))
    with pytest.raises(CheckpointMismatch, match="different sweep") as info:
        sweep(p, checkpoint=ck, **kw)
    assert named in str(info.value) and "\n" not in str(info.value)
    assert sorted(p.name for p in ck.iterdir()) == before  # left as it was


def test_checkpoint_directory_that_is_no_checkpoint_is_refused(params, tmp_path):
    (tmp_path / "data.txt").write_text("mine")
    with pytest.raises(errors.ConfigError, match="holds no checkpoint manifest"):
        sweep(params, checkpoint=tmp_path, **KW)
    assert (tmp_path / "data.txt").read_text() == "mine"
    np.testing.assert_equal(sorted(p.name for p in tmp_path.iterdir()), ["data.txt"])
