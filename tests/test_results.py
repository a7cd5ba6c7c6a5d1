import json

import numpy as np
import pytest
import xarray as xr

from railjax.common.units import kmh_to_ms
from railjax.io import summary
from railjax.io.results import load_dataset, save_dataset, simulation_to_dataset, sweep_to_dataset
from railjax.model.options import ModelOptions
from railjax.model.params import UNITS
from railjax.model.presets import load_preset
from railjax.solve.integrate import POINTS, STATUS_NAMES, Metrics, Series
from railjax.solve.plan import RunPlan
from railjax.solve.sweep import SweepResult

NQ, NS, NN = 2, 2, 5
SPEEDS = np.array([100.0, 200.0])
F_LINE = (1.5, 4.0)  # one line per speed [Hz]


def _plan(step_m=0.05, n_sub=10, lead_in_m=50.0, length_m=500.0):
    i_start = int(round(lead_in_m / step_m))
    i_end = i_start + int(round(length_m / step_m))
    return RunPlan(
        step_m=step_m,
        n_saves=-(-i_end // n_sub),
        n_sub=n_sub,
        i_start=i_start,
        i_end=i_end,
        save=True,
        options=ModelOptions(),
    )


def synthetic_sweep(seed=0, with_series=True, diverged_member=(1, 0, 3)):
    """A SweepResult built by hand, shaped as engine.sweep returns it."""
    rng = np.random.default_rng(seed)
    plan = _plan()
    lead = (NQ, NS, NN)
    diverged = np.zeros(lead, bool)
    if diverged_member is not None:
        diverged[diverged_member] = True
    flange = rng.random(lead) < 0.3
    flange |= diverged
    status = np.where(diverged, 2, np.where(flange, 1, 0)).astype(np.int32)
    metrics = Metrics(
        acc_max=rng.uniform(0.2, 0.5, lead + (3,)),
        acc_rms=rng.uniform(0.05, 0.15, lead + (3,)),
        u_max=rng.uniform(2e-3, 6e-3, lead + (4,)),
        sum_y_max=rng.uniform(5e3, 2e4, lead + (4,)),
        y_over_q_max=rng.uniform(0.05, 0.3, lead + (4,)),
        q_min=rng.uniform(3e4, 5e4, lead + (4,)),
        flange_contact=flange,
        diverged=diverged,
        status=status,
    )
    if diverged_member is not None:
        # A diverged member's numbers are garbage: large enough to move any statistic.
        metrics.acc_max[diverged_member] = 50.0
        metrics.acc_rms[diverged_member] = 20.0
        metrics.u_max[diverged_member] = 0.05
    series = None
    if with_series:
        n = plan.n_saves
        dist = np.arange(n) * plan.n_sub * plan.step_m
        v = kmh_to_ms(SPEEDS)
        time = np.broadcast_to((dist[None, :] / v[:, None])[None, :, None, :], lead + (n,))
        acc = np.empty(lead + (n, 3))
        for i in range(NS):
            t = time[0, i, 0]
            line = 0.1 * np.sin(2 * np.pi * F_LINE[i] * t)
            acc[:, i] = line[None, None, :, None] + 0.01 * rng.standard_normal((NQ, NN, n, 3))
        acc[diverged_member] = 1e3 * rng.standard_normal((n, 3))
        series = Series(
            time=np.array(time),
            distance=np.broadcast_to(dist, lead + (n,)).copy(),
            acc=acc,
            u=rng.normal(0, 2e-3, lead + (n, 4)),
            sum_y=rng.normal(0, 5e3, lead + (n, 4)),
            y=rng.normal(0, 5e3, lead + (n, 4, 2)),
            q=rng.normal(5.4e4, 1e3, lead + (n, 4, 2)),
            state=rng.normal(0, 1e-3, lead + (n, 38)),
        )
    settings = {
        "qualities": ["QN1", "QN2"],
        "vmax_kmh": 200.0,
        "sigmas_m": [0.8e-3, 1.1e-3],
        "speeds_kmh": SPEEDS.tolist(),
        "n_seeds": NN,
        "seed0": 0,
        "length_m": 500.0,
        "lead_in_m": 50.0,
        "step_m": plan.step_m,
        "dx_m": 0.25,
        "save_rate_hz": 50.0,
        "options": {"creep_law": "polach", "flange": "exact", "normal_load_passes": 2},
        "include_gravity": False,
    }
    return SweepResult(
        metrics=metrics,
        series=series,
        qualities=("QN1", "QN2"),
        sigmas_m=np.array([0.8e-3, 1.1e-3]),
        speeds_kmh=SPEEDS,
        seeds=np.arange(NN),
        plan=plan,
        settings=settings,
    )


@pytest.fixture(scope="module")
def params():
    return load_preset()


def test_dataset_layout(params):
    res = synthetic_sweep()
    ds = sweep_to_dataset(res, params)
    assert ds.acc_max.dims == ("quality", "speed", "seed", "point")
    assert ds.u_max.dims == ("quality", "speed", "seed", "wheelset")
    assert ds.acc.dims == ("quality", "speed", "seed", "time", "point")
    assert ds.wheel_q.dims == ("quality", "speed", "seed", "time", "wheelset", "wheel")
    assert ds.time_s.dims == ("speed", "time")
    assert ds.psd.dims == ("quality", "speed", "point", "frequency")
    assert list(ds.point.values) == list(POINTS)
    assert list(ds.wheelset.values) == [1, 2, 3, 4]
    for name in ds.data_vars:
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
    assert ds.acc_max.attrs["units"] == "m/s^2"
    assert ds.psd.attrs["units"] == "(m/s^2)^2/Hz"
    assert ds.status.attrs["flag_meanings"].split() == [
        STATUS_NAMES[k].replace(" ", "_") for k in sorted(STATUS_NAMES)
    ]
    assert ds.attrs["parameters"]["c_yc"]["unit"] == UNITS["c_yc"]
    # The distance grid is shared; time along it is distance / speed.
    np.testing.assert_allclose(
        ds.time_s.values, ds.distance_m.values[None, :] / kmh_to_ms(SPEEDS[:, None])
    )
    # Evaluated stretch: [lead_in, lead_in + length) of the leading wheelset.
    d_eval = ds.distance_m.values[ds.evaluated.values]
    assert d_eval[0] == pytest.approx(50.0) and d_eval[-1] < 550.0
    # Each speed's seed-averaged spectrum peaks at its line; the diverged member is left out
    # (its white noise of 1e3 m/s^2 would otherwise dominate).
    for i in range(NS):
        f_pk = ds.peak_frequency.isel(speed=i, peak=0).values
        np.testing.assert_allclose(f_pk, F_LINE[i], atol=0.07)
    assert int(ds.psd_n_members.sel(quality="QN1", speed=100.0)) == NN
    assert int(ds.psd_n_members.sel(quality="QN2", speed=100.0)) == NN - 1
    assert float(ds.psd.isel(quality=1, speed=0).max()) < 1.0
    # Above the 100 km/h record's Nyquist frequency its PSD is NaN; the 200 km/h one is not.
    nyq = ds.sampling_rate_hz.values / 2
    above = ds.frequency.values > nyq[0] + 1e-9
    assert above.any()
    assert np.isnan(ds.psd.isel(speed=0).values[..., above]).all()
    assert np.isfinite(ds.psd.isel(speed=1).values).all()


def test_netcdf_round_trip(tmp_path, params):
    res = synthetic_sweep()
    ds = sweep_to_dataset(res, params, include_state=True)
    path = save_dataset(ds, tmp_path / "sweep.nc")
    back = load_dataset(path)
    assert dict(back.sizes) == dict(ds.sizes)
    assert set(back.variables) == set(ds.variables)
    for name in ds.variables:
        assert back[name].dims == ds[name].dims, name
        np.testing.assert_array_equal(back[name].values, ds[name].values, err_msg=name)
        assert back[name].dtype.kind == ds[name].dtype.kind or ds[name].dtype.kind == "U", name
        assert back[name].attrs.get("units") == ds[name].attrs.get("units"), name
    assert back.flange_contact.dtype == bool
    assert back.attrs["settings"] == res.settings
    assert back.attrs["settings"]["save_rate_hz"] == 50.0
    assert back.attrs["parameters"] == ds.attrs["parameters"]
    # Saving what was loaded gives the same file contents again.
    again = load_dataset(save_dataset(back, tmp_path / "again.nc"))
    xr.testing.assert_identical(again.drop_attrs(), back.drop_attrs())
    # Written compressed (lossless deflate): the series arrays are stored gzip'ed.
    with xr.open_dataset(path, engine="h5netcdf") as raw:
        assert raw["acc"].encoding.get("compression") == "gzip" or raw["acc"].encoding.get("zlib")
        assert raw["acc"].encoding.get("shuffle")


def test_json_attrs_encoded_on_disk(tmp_path):
    ds = xr.Dataset(
        {"a": ("x", np.arange(3.0), {"units": "m", "long_name": "a", "meta": {"k": [1, 2]}})},
        attrs={"settings": {"save_rate_hz": None, "flag": True}, "n": 3, "v": [1.0, 2.0]},
    )
    path = save_dataset(ds, tmp_path / "attrs.nc")
    raw = xr.load_dataset(path, engine="h5netcdf")
    assert json.loads(raw.attrs["settings"]) == {"save_rate_hz": None, "flag": True}
    assert raw.attrs["json_attrs"] == "settings"
    back = load_dataset(path)
    assert back.attrs["settings"] == {"save_rate_hz": None, "flag": True}
    assert back.attrs["n"] == 3
    assert back.a.attrs["meta"] == {"k": [1, 2]}


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    ds = sweep_to_dataset(synthetic_sweep(with_series=False))
    target = tmp_path / "out.nc"

    def fail_mid_write(self, path, *args, **kwargs):
        with open(path, "wb") as fh:
            fh.write(b"\x89HDF half a file")
        raise RuntimeError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", fail_mid_write)
    with pytest.raises(RuntimeError, match="disk full"):
        save_dataset(ds, target)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_keeps_previous_file(tmp_path, monkeypatch):
    ds = sweep_to_dataset(synthetic_sweep(with_series=False))
    target = save_dataset(ds, tmp_path / "out.nc")
    before = target.read_bytes()

    def fail(self, path, *args, **kwargs):
        open(path, "wb").close()
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", fail)
    with pytest.raises(KeyboardInterrupt):
        save_dataset(ds, target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.nc"]


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    import subprocess
    import sys

    from railjax.common.safeio import temporary_name

    ds = sweep_to_dataset(synthetic_sweep(with_series=False))
    target = tmp_path / "out.nc"
    dead_pid = subprocess.Popen([sys.executable, "-c", "pass"])
    dead_pid.wait()  # reaped: no process has this pid now
    stale = temporary_name(target, dead_pid.pid)
    stale.write_bytes(b"\x89HDF half a file of a killed writer")
    other = tmp_path / ".other.nc.1.tmp"  # another target's: not ours to touch
    other.write_bytes(b"")
    save_dataset(ds, target)
    assert not stale.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.nc.1.tmp", "out.nc"]


def test_diverged_members_are_nan_in_the_dataset(tmp_path):
    bad = (1, 0, 3)
    res = synthetic_sweep(diverged_member=bad)
    ds = load_dataset(save_dataset(sweep_to_dataset(res), tmp_path / "d.nc"))
    assert int(ds.status.values[bad]) == 2 and bool(ds.diverged.values[bad])
    for name in ("acc_max", "acc_rms", "u_max", "sum_y_max", "y_over_q_max", "q_min"):
        a = ds[name].values
        assert np.isnan(a[bad]).all(), name
        ok = ~np.asarray(res.metrics.diverged)
        np.testing.assert_array_equal(a[ok], np.asarray(getattr(res.metrics, name))[ok])
        assert "NaN for diverged" in ds[name].attrs["comment"]
    assert ds.flange_contact.dtype == bool and ds.status.dtype.kind == "i"


def test_save_rejects_other_suffix(tmp_path):
    ds = sweep_to_dataset(synthetic_sweep(with_series=False))
    with pytest.raises(ValueError, match=".nc"):
        save_dataset(ds, tmp_path / "out.h5")


def test_summarise_against_numpy_excluding_diverged():
    bad = (1, 0, 3)
    res = synthetic_sweep(diverged_member=bad)
    s = summary.summarise(res)
    runs = s["runs"]
    assert len(runs) == NQ * NS
    m = res.metrics
    for r in runs:
        iq = res.qualities.index(r["quality"])
        iv = list(SPEEDS).index(r["speed_kmh"])
        ok = ~m.diverged[iq, iv]
        assert r["n_seeds"] == NN
        assert r["n_failed"] == int((~ok).sum())
        assert r["n_flange_contact"] == int(m.flange_contact[iq, iv].sum())
        for ip, p in enumerate(POINTS):
            for key, field in (("max", m.acc_max), ("rms", m.acc_rms)):
                x = field[iq, iv, ok, ip]
                want = dict(
                    zip(("p5", "median", "p95"), np.percentile(x, [5, 50, 95]), strict=True)
                )
                for stat, value in want.items():
                    assert r["points"][p][key][stat] == pytest.approx(value, rel=1e-12)
        u = m.u_max[iq, iv, ok] * 1e3
        np.testing.assert_allclose(r["wheelset_max_u_mm"]["median"], np.median(u, axis=0))
        np.testing.assert_allclose(r["wheelset_max_u_mm"]["p95"], np.percentile(u, 95, axis=0))
        assert r["spectral_peaks_hz"] and abs(r["spectral_peaks_hz"][0] - F_LINE[iv]) < 0.07
    # The diverged member really was left out: its 50 m/s^2 would be the max of the band.
    r = next(r for r in runs if r["quality"] == "QN2" and r["speed_kmh"] == 100.0)
    assert r["n_failed"] == 1 and r["points"]["centre"]["max"]["p95"] < 1.0
    json.dumps(s)  # plain JSON types only


def test_summarise_leaves_out_non_finite_members():
    # One rule for every band: a non-diverged member without a finite value is left out too.
    res = synthetic_sweep(with_series=False, diverged_member=None)
    res.metrics.acc_rms[0, 0, 2, 1] = np.nan
    res.metrics.acc_max[0, 0, :, 0] = np.nan
    res.metrics.u_max[0, 0, 1, 3] = np.inf
    r = summary.summarise(res)["runs"][0]
    x = np.delete(res.metrics.acc_rms[0, 0, :, 1], 2)
    assert r["points"]["front"]["rms"]["median"] == pytest.approx(np.median(x), rel=1e-12)
    assert r["points"]["centre"]["max"] == {"median": None, "p5": None, "p95": None}
    u = np.delete(res.metrics.u_max[0, 0, :, 3], 1) * 1e3
    assert r["wheelset_max_u_mm"]["median"][3] == pytest.approx(np.median(u), rel=1e-12)
    assert r["n_failed"] == 0


def test_non_finite_attributes_are_written_as_null(tmp_path):
    ds = xr.Dataset({"a": ("x", np.arange(2.0))}, attrs={"settings": {"rate": np.nan, "n": 2}})
    raw = xr.load_dataset(save_dataset(ds, tmp_path / "nan.nc"), engine="h5netcdf")
    assert raw.attrs["settings"] == '{"rate": null, "n": 2}'  # strict JSON, no NaN token


def test_summarise_all_diverged_gives_none():
    res = synthetic_sweep(with_series=False, diverged_member=None)
    res.metrics.diverged[0, 0, :] = True
    r = summary.summarise(res)["runs"][0]
    assert r["n_failed"] == NN
    assert r["points"]["front"]["rms"] == {"median": None, "p5": None, "p95": None}
    assert r["wheelset_max_u_mm"]["median"] == [None] * 4
    assert r["spectral_peaks_hz"] == []


def test_plot_sweep_writes_pngs(tmp_path, params):
    import dataclasses

    import jax

    from railjax.io.plotting import plot_sweep

    full = synthetic_sweep()
    # QN2 only (it holds the diverged member): fewer PNGs to encode.
    res = dataclasses.replace(
        full,
        metrics=jax.tree_util.tree_map(lambda a: a[1:], full.metrics),
        series=jax.tree_util.tree_map(lambda a: a[1:], full.series),
        qualities=full.qualities[1:],
        sigmas_m=full.sigmas_m[1:],
    )
    paths = plot_sweep(res, tmp_path / "fig", params=params)
    # u, acc, C_Cy(t), sum Y_2m(x), psd and umax per (quality, speed).
    assert len(paths) == 6 * NS
    names = {p.name for p in paths}
    assert {"comfort_QN2_200kmh.png", "sum_y_2m_QN2_100kmh.png"} <= names
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulation_to_dataset_single_run(tmp_path, params):
    import jax

    from railjax.solve.simulate import SimulationResult

    res = synthetic_sweep()
    member = (1, 1, 0)  # QN2, 200 km/h, seed 0
    sim = SimulationResult(
        metrics=jax.tree_util.tree_map(lambda a: np.asarray(a)[member], res.metrics),
        series=jax.tree_util.tree_map(lambda a: np.asarray(a)[member], res.series),
        plan=res.plan,
        speed_kmh=200.0,
    )
    ds = simulation_to_dataset(sim, params)
    assert ds.acc_max.dims == ("point",) and ds.u.dims == ("time", "wheelset")
    assert ds.psd.dims == ("point", "frequency") and ds.time_s.dims == ("time",)
    assert float(ds.speed) == 200.0
    np.testing.assert_allclose(ds.peak_frequency.isel(peak=0), F_LINE[1], atol=0.07)
    back = load_dataset(save_dataset(ds, tmp_path / "one.nc"))
    np.testing.assert_array_equal(back.acc.values, ds.acc.values)
    assert back.attrs["settings"]["speed_kmh"] == 200.0
    assert back.attrs["settings"]["options"]["creep_law"] == ModelOptions().creep_law
