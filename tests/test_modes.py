"""Modal analysis: Jacobian against the assembled matrices, Klingel wavelengths, critical speed."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from json_units import missing_units

import railjax
from railjax.analysis import critical_speed
from railjax.analysis import modes as modes_mod
from railjax.cli import main
from railjax.common.units import kmh_to_ms, ms_to_kmh
from railjax.model import conventions as cv
from railjax.model import linearise as linearise_mod
from railjax.model.creep import contact_patch
from railjax.model.linearise import KALKER, jacobian, jacobian_si
from railjax.model.suspension import suspension_matrices


@pytest.fixture(scope="module")
def ref():
    return railjax.load_preset("dumitriu2016")


def test_suspension_rows_of_jacobian_equal_assembled_matrices(ref):
    a = np.asarray(jax.jit(linearise_mod.linearise)(ref, 100.0))
    m = suspension_matrices(ref)
    inv_m = 1 / np.asarray(m.mass)
    k_tot = np.asarray(m.stiffness + m.gravity)
    c_s = np.asarray(m.damping)
    body = slice(0, 9)  # carbody and bogie coordinates: no contact force acts on them
    rows = slice(cv.N_Q, cv.N_Q + 9)
    acc_q = a[rows, : cv.N_Q]
    acc_dq = a[rows, cv.N_Q : 2 * cv.N_Q]
    want_q = -inv_m[body, None] * k_tot[body]
    want_dq = -inv_m[body, None] * c_s[body]
    # Forward-mode derivatives of a linear map are exact up to float64 rounding.
    np.testing.assert_allclose(acc_q, want_q, rtol=1e-10, atol=1e-10 * np.abs(want_q).max())
    np.testing.assert_allclose(acc_dq, want_dq, rtol=1e-10, atol=1e-10 * np.abs(want_dq).max())
    # The spin perturbations act on the bodies only through the wheelsets: exactly zero here.
    assert np.all(a[rows, 2 * cv.N_Q :] == 0.0)
    # d(q)/dt = dq exactly.
    np.testing.assert_array_equal(a[: cv.N_Q, cv.N_Q : 2 * cv.N_Q], np.eye(cv.N_Q))


def test_reference_car_modes(ref):
    speeds = np.array([30.0, 100.0, 200.0])
    res = modes_mod.modes_vs_speed(ref, speeds)
    for ms in res.mode_sets:
        # With primary suspension and creep, no eigenvalue is neutral.
        assert ms.n_neutral == 0
        assert ms.stable, f"unstable at {ms.speed_kmh:g} km/h: max Re {ms.max_real_part:g}"
        assert np.all(np.diff(ms.frequency_hz) >= 0)  # sorted by frequency
        # 38 eigenvalues = 2 per oscillatory mode + 1 per real one.
        assert 2 * len(ms.frequency_hz) + len(ms.real_eigenvalues) == cv.N_STATE
        np.testing.assert_allclose(ms.energy_share.sum(axis=1), 1.0, rtol=1e-12)  # normalised
    # The carbody's lowest modes lie in the usual 0.5-2 Hz band of passenger cars.
    ms = res.mode_sets[1]
    body = [f for f, d in zip(ms.frequency_hz, ms.dominant, strict=True) if d.startswith("carbody")]
    assert len(body) >= 3 and 0.3 < min(body) < 2.0
    # docs/api.md (what the identification found) states the carbody lines at 200 km/h (`railjax
    # paper`'s modal analysis) to three decimals: 0.458, 0.777, 1.202 Hz, the same for both
    # presets. The tolerance 5e-4 Hz is that rounding. Measured: the identified preset 0.4579,
    # 0.7775, 1.2016 Hz; the as-read one 0.4580, 0.7773 and 1.2007 Hz, whose upper sway rounds
    # to 1.201: docs/api.md's 1.202 is the identified preset's, and the two presets' lines agree to
    # 1e-3 Hz (docs/api.md: "do not depend on the unknowns"), which is what is asserted for the
    # as-read car's upper sway.
    readme = {"carbody lower sway": 0.458, "carbody yaw": 0.777, "carbody upper sway": 1.202}
    identified = modes_mod.modes_vs_speed(railjax.load_preset("dumitriu2016-identified"), speeds)
    lines = {}
    for name, ms in (("as-read", res.mode_sets[2]), ("identified", identified.mode_sets[2])):
        assert ms.speed_kmh == 200.0
        lines[name] = {}
        for label in readme:  # one mode of each label at 200 km/h
            (f,) = [f for f, d in zip(ms.frequency_hz, ms.dominant, strict=True) if d == label]
            lines[name][label] = f
    for key, hz in readme.items():
        assert lines["identified"][key] == pytest.approx(hz, abs=5e-4), key
        assert lines["as-read"][key] == pytest.approx(lines["identified"][key], abs=1e-3), key
        if key != "carbody upper sway":
            assert lines["as-read"][key] == pytest.approx(hz, abs=5e-4), key


def _free_wheelsets(ref, roll_coeff):
    """Primary suspension (nearly) absent; the creep terms dominate every other force."""
    return railjax.with_values(
        ref,
        k_yb=1e-3, k_xb=1e-3, c_yb=1e-3, c_xb=1e-3,
        eps_gamma=0.0,  # no gravitational stiffness
        gamma0=0.0,  # no contact-angle spin stiffness, no load-transfer coupling
        conicity=0.2,
        roll_coeff=roll_coeff,
        young_modulus=1e13,  # the largest accepted: creep coefficients x(1e13/2.1e11)^(1/3) = 3.6
    )  # fmt: skip


def _kinematic_frequency(ms):
    """Lowest-frequency oscillatory mode dominated by the wheelsets [Hz]."""
    f = [f for f, d in zip(ms.frequency_hz, ms.dominant, strict=True) if d.startswith("wheelset")]
    return min(f)


@pytest.mark.parametrize("roll_coeff", [0.0, 0.2])
def test_klingel_wavelength_of_free_wheelset(ref, roll_coeff):
    p = _free_wheelsets(ref, roll_coeff)
    c = p.contact
    r0, e0, lam = float(c.r0), float(c.e0), float(c.conicity)
    l_w = 2 * math.pi * math.sqrt(r0 * e0 / lam)
    want = l_w * math.sqrt(1 + r0 * roll_coeff / e0)
    speed_kmh = 18.0  # low speed: inertia and gyroscopic terms small against the creep forces
    ms = modes_mod.modes(p, speed_kmh)
    wavelength = kmh_to_ms(speed_kmh) / _kinematic_frequency(ms)
    # docs/contact.md §1, to 1 %; the finite creep coefficients leave about 0.01 % here.
    assert wavelength == pytest.approx(want, rel=1e-2)
    if roll_coeff:
        # The roll-rate term makes the wave 5.9 % longer: the test tells it from Klingel's L_w.
        assert abs(wavelength / l_w - 1) > 0.03


def test_kinematic_wavelength_of_rigid_bogie(ref):
    # Wheelsets held rigidly in the bogie (stiff primary, axle-height primary plane), bogie freed
    # from the carbody (secondary nearly absent), no gravitational or spin stiffness.
    soft = 1e-3
    p = railjax.with_values(
        ref,
        k_yb=1e10, k_xb=1e10, c_yb=soft, c_xb=soft,
        k_yc=soft, k_xc=soft, c_yc=soft, c_xc=soft,
        h_b1=0.0, eps_gamma=0.0, gamma0=0.0, conicity=0.2, roll_coeff=0.0, young_modulus=1e13,
    )  # fmt: skip
    c, a_b = p.contact, float(p.geometry.a_b)
    r0, e0, lam = float(c.r0), float(c.e0), float(c.conicity)
    patch = contact_patch(p)
    f22_over_f11 = float(patch.c22 / patch.c11)
    l_w = 2 * math.pi * math.sqrt(r0 * e0 / lam)
    # Quasi-static rigid bogie: lateral creep vanishes, yaw balance f11 e0 (e0 dyaw/V + lam y/r0)
    # + f22 a_b^2 dyaw/V = 0, so L_t = L_w sqrt(1 + (f22/f11) (a_b/e0)^2); the textbook
    # L_w sqrt(1 + (a_b/e0)^2) is the f11 = f22 case.
    want = l_w * math.sqrt(1 + f22_over_f11 * (a_b / e0) ** 2)
    speed_kmh = 18.0
    wavelength = kmh_to_ms(speed_kmh) / _kinematic_frequency(modes_mod.modes(p, speed_kmh))
    # 1 % as for the free wheelset; finite creep coefficients and the spin term leave ~0.01 %.
    assert wavelength == pytest.approx(want, rel=1e-2)


def test_critical_speed_is_a_zero_crossing(ref):
    # The reference car has a linear critical speed below 600 km/h (bogie hunting, ~233 km/h).
    crit = critical_speed.find_critical_speed(ref)
    assert crit.found and not crit.unstable_at_v_min
    below, above = modes_mod.spectra(ref, [crit.speed_kmh - 1.0, crit.speed_kmh + 1.0]).eigenvalues
    # Bisection to 0.1 km/h: 1 km/h either side lies on each side of the crossing.
    assert np.max(below.real) < 0 < np.max(above.real)
    # The crossing mode oscillates (hunting), it is not a real divergence.
    assert crit.frequency_hz > 1.0


def test_critical_speed_not_found_flags():
    # Search below any plausible critical speed: flagged as stable, speed NaN (no crossing).
    p = railjax.load_preset()
    crit = critical_speed.find_critical_speed(p, 10.0, 40.0, n_grid=2)
    assert not crit.found and math.isnan(crit.speed_kmh) and crit.margin < 0
    assert not crit.unstable_at_v_min and math.isnan(critical_speed.critical_speed(p, 10.0, 40.0))
    assert (crit.v_min_kmh, crit.v_max_kmh) == (10.0, 40.0)


@pytest.mark.parametrize("speeds_kmh", [[1.0], [100.0, 700.0], [float("nan")], []])
def test_speeds_outside_the_accepted_range_raise(ref, speeds_kmh):
    with pytest.raises(railjax.ConfigError, match="speed"):
        modes_mod.modes_vs_speed(ref, speeds_kmh)


def test_bad_critical_speed_search_range_raises(ref):
    with pytest.raises(railjax.ConfigError, match="v_min_kmh < v_max_kmh"):
        critical_speed.find_critical_speed(ref, 300.0, 100.0)
    with pytest.raises(railjax.ConfigError, match="outside"):
        critical_speed.find_critical_speed(ref, 1.0, 100.0)


def test_speeds_in_kmh_match_the_si_core(ref):
    # The public km/h functions and the SI vector field agree: the Jacobian at 100 km/h is the one
    # at the same speed in m/s, and the mode sets report the speed they were asked for.
    model = railjax.model.dynamics.prepare(ref)
    a_kmh = np.asarray(jax.jit(jacobian)(model, 100.0))
    a_si = np.asarray(jax.jit(jacobian_si, static_argnums=2)(model, kmh_to_ms(100.0), KALKER))
    # Same matrix up to the one rounding of the speed conversion (inside or outside jit).
    np.testing.assert_allclose(a_kmh, a_si, rtol=1e-13, atol=1e-13 * np.abs(a_si).max())
    res = modes_mod.modes_vs_speed(ref, [50.0, 150.0])
    assert [ms.speed_kmh for ms in res.mode_sets] == [50.0, 150.0]
    assert res.speeds_kmh.tolist() == [50.0, 150.0]
    assert ms_to_kmh(kmh_to_ms(150.0)) == pytest.approx(150.0, rel=1e-15)


def test_vmap_over_speeds_equals_loop(ref):
    speeds = np.array([40.0, 120.0, 250.0])
    batched = modes_mod.spectra(ref, speeds)
    model = railjax.model.dynamics.prepare(ref)
    for i, v in enumerate(speeds):
        a = jax.jit(linearise_mod.jacobian)(model, jnp.asarray(v))
        lam_loop = np.linalg.eigvals(np.asarray(a))
        lam_vmap = batched.eigenvalues[i]
        # Same matrix through two eig implementations: sorted spectra agree to rounding.
        key = lambda z: np.lexsort((z.imag, z.real))  # noqa: E731
        np.testing.assert_allclose(
            lam_vmap[key(lam_vmap)], lam_loop[key(lam_loop)], rtol=1e-7, atol=1e-7
        )


def test_cli_json(capsys):
    assert main(["modes", "--speed-kmh", "100", "200", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    doc = json.loads(out[0])
    assert {"speed_kmh", "modes", "critical_speed_kmh"} <= set(doc)
    assert doc["speed_kmh"] == [100.0, 200.0] and len(doc["modes"]) == 2
    assert {"frequency_hz", "damping_ratio", "dominant"} <= set(doc["modes"][0][0])
    assert missing_units(doc) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["--speed-kmh", "0"],
        ["--speed-kmh", "4"],
        ["--speed-kmh", "700"],
        ["--speed-kmh", "fast"],
        ["--speed-kmh", "nan"],
        ["--preset", "nosuchcar"],
        ["--set", "nosuch=1"],
        ["--set", "c_yc=-5"],
        ["--set", "c_yc=abc"],
    ],
)
def test_cli_bad_input(argv, capsys):
    assert _exit_status(["modes", *argv, "--json"]) == 2
    err = capsys.readouterr()
    assert err.out == ""
    assert len(err.err.strip().splitlines()) == 1 and err.err.startswith("railjax: error:")


def _exit_status(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors exit directly
        return exc.code


def test_sway_labels_follow_the_roll_centre():
    # Lower sway rolls about a centre below the carbody's centre of mass (lower-centre roll),
    # upper sway about one above it. Check the labels against the eigenvectors themselves.
    from railjax.analysis.modes import modes
    from railjax.model import conventions as cv
    from railjax.model.linearise import linearise

    params = railjax.load_preset()
    a = np.asarray(jax.jit(linearise)(params, 100.0))
    lam, vec = np.linalg.eig(a)
    records = modes(params, 100.0).records()
    checked = 0
    for rec in records:
        if "sway" not in rec["dominant"]:
            continue
        k = np.argmin(np.abs(lam.imag / (2 * np.pi) - rec["frequency_hz"]) + (lam.imag <= 0))
        depth = -(vec[cv.I_Y_C, k] / vec[cv.I_ROLL_C, k]).real  # roll centre below the CoM [m]
        assert (depth > 0) == (rec["dominant"] == "carbody lower sway"), rec
        checked += 1
    assert checked == 2


def test_pair_labels_say_in_phase_or_anti_phase_from_the_eigenvectors():
    # The car is symmetric fore and aft: its bogie and wheelset modes come in near pairs, one
    # with the front and rear members in phase, one in anti-phase. Checked against eig's vectors.
    from railjax.analysis.modes import modes
    from railjax.model.linearise import linearise

    params = railjax.load_preset()
    a = np.asarray(jax.jit(linearise)(params, 200.0))
    lam, vec = np.linalg.eig(a)
    ms = modes(params, 200.0)
    members = {}
    for f, label in zip(ms.frequency_hz, ms.dominant, strict=True):
        if not label.startswith(("bogie", "wheelset")):
            continue
        body_kind, member = label.split(", ")
        assert member in ("in phase", "anti-phase", "front", "rear"), label
        k = np.argmin(np.abs(lam.imag / (2 * np.pi) - f) + (lam.imag <= 0))
        v = vec[cv.N_Q : 2 * cv.N_Q, k]  # velocities
        pair = {"bogie lateral": cv.I_Y_B, "bogie roll": cv.I_ROLL_B, "bogie yaw": cv.I_YAW_B,
                "wheelset lateral": cv.I_Y_W, "wheelset yaw": cv.I_YAW_W}[body_kind]  # fmt: skip
        half = len(pair) // 2
        corr = np.real(np.vdot(v[list(pair[half:])], v[list(pair[:half])]))
        if member in ("in phase", "anti-phase"):
            assert (corr > 0) == (member == "in phase"), (f, label, corr)
        members.setdefault((body_kind, round(f, 1)), set()).add(member)
    # The 4.4 Hz bogie lateral pair and the wheelset yaw pairs: one of each.
    assert members[("bogie lateral", 4.4)] == {"in phase", "anti-phase"}
    assert sum(m == {"in phase", "anti-phase"} for m in members.values()) >= 4


def test_campbell_diagram(ref):
    from matplotlib.figure import Figure

    from railjax.io.study_plots import plot_campbell

    res = modes_mod.modes_vs_speed(ref, [60.0, 120.0, 180.0])
    axes = Figure().subplots(2, 1)
    ax_f, ax_z = plot_campbell(res, axes=axes, max_frequency_hz=None)
    assert (ax_f, ax_z) == tuple(axes)
    # One point per oscillatory mode and speed, at the speed in km/h.
    n_modes = sum(len(ms.frequency_hz) for ms in res.mode_sets)
    offsets = np.concatenate([c.get_offsets() for c in ax_f.collections])
    assert len(offsets) == n_modes
    assert set(offsets[:, 0]) == {60.0, 120.0, 180.0}
