"""Draw docs/figures/overview.png, README's figure: a track, the car's response, a sweep.

Run from the repository root: ``python docs/figures/overview.py`` (about a minute on 2 cores).
Three panels: a QN2 alignment realisation (D1 band 3-25 m and the synthesised 1-120 m band),
the floor lateral acceleration of the reference car running over it at 200 km/h, and the
Monte Carlo median and 5-95 % range of the worst-point rms over QN1 and QN2 realisations
against speed.
"""

from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import railjax  # noqa: E402
from railjax.io.plotting import plot_floor_acceleration  # noqa: E402
from railjax.model.spectrum import quality_sigma  # noqa: E402
from railjax.model.track import band_pass  # noqa: E402

OUT = Path(__file__).resolve().parent / "overview.png"
SPEEDS_KMH = [100.0, 140.0, 180.0, 200.0, 220.0]
SEEDS, LENGTH_M = 8, 500.0


def main() -> None:
    """Compute the three panels and write :data:`OUT`."""
    railjax.configure(host_devices="all")
    params = railjax.load_preset("dumitriu2016")
    sigma = quality_sigma("QN2", 200.0)
    track = railjax.sample_alignment(jax.random.key(0), sigma, length_m=700.0, dx_m=0.25)
    run = railjax.simulate(params, track, 200.0, length_m=LENGTH_M, save_rate_hz=200.0)
    res = railjax.sweep(params, speeds_kmh=SPEEDS_KMH, qualities=("QN1", "QN2"), n_seeds=SEEDS,
                        config=railjax.RunConfig(length_m=LENGTH_M))  # fmt: skip

    fig, (ax_t, ax_a, ax_s) = plt.subplots(3, 1, figsize=(8, 9), layout="constrained")
    x = np.arange(np.asarray(track.values).size) * float(track.dx)
    keep = x <= 300.0
    ax_t.plot(x[keep], 1e3 * np.asarray(track.values)[keep], lw=0.7, color="0.55",
              label="synthesised, 1-120 m")  # fmt: skip
    d1 = np.asarray(band_pass(track.values, track.dx))
    ax_t.plot(x[keep], 1e3 * d1[keep], lw=1.0, color="tab:blue",
              label=f"D1 band 3-25 m (std {1e3 * sigma:.1f} mm)")  # fmt: skip
    ax_t.set(xlabel="distance [m]", ylabel="alignment [mm]",
             title="QN2 track alignment (UIC 518, speed class 160-200 km/h), seed 0")  # fmt: skip
    ax_t.legend(loc="upper center", ncol=2, fontsize="small")
    ax_t.set_ylim(top=1.6 * ax_t.get_ylim()[1])

    t = np.asarray(run.series.time)
    show = t <= 3.0
    plot_floor_acceleration(t[show], np.asarray(run.series.acc)[show], ax=ax_a)
    ax_a.set_title("dumitriu2016 car over it at 200 km/h: floor lateral acceleration")
    ax_a.legend(loc="upper center", ncol=3, fontsize="small")
    ax_a.set_ylim(top=1.5 * ax_a.get_ylim()[1])

    worst = np.asarray(res.metrics.acc_rms).max(axis=-1)  # (quality, speed, seed)
    for iq, (q, color) in enumerate((("QN1", "tab:green"), ("QN2", "tab:red"))):
        lo, med, hi = np.percentile(worst[iq], [5, 50, 95], axis=-1)
        ax_s.fill_between(SPEEDS_KMH, lo, hi, color=color, alpha=0.2)
        ax_s.plot(SPEEDS_KMH, med, "o-", color=color, label=f"{q}: median, 5-95 % of {SEEDS}")
    title = f"Monte Carlo sweep: {SEEDS} track realisations x {LENGTH_M:.0f} m per point"
    ax_s.set(xlabel="speed [km/h]", ylabel="worst-point rms [m/s²]", ylim=(0, None), title=title)
    ax_s.legend(loc="upper left", fontsize="small")
    fig.savefig(OUT, dpi=110)
    print(OUT)


if __name__ == "__main__":
    main()
