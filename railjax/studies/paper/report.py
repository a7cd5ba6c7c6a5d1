"""The paper study's report: comparison with Table 2, the paper's claim, and the Markdown text.

What goes in: the report dict assembled by :mod:`railjax.studies.paper.study` (plain JSON types, see
:func:`railjax.common.jsonio.to_jsonable`). What comes out: :func:`compare_with_paper` and
:func:`check_claim` (records that go into the report), and :func:`render_markdown`, ``report.md``
built section by section. Nothing here runs a simulation.
"""

from __future__ import annotations

import math

import numpy as np

from railjax.solve.integrate import POINTS
from railjax.studies.paper.scenario import (
    BODY_MODES,
    PAPER_CLAIM,
    PAPER_TABLE2,
    POINT_NAMES,
    SPEEDS_KMH,
    STATISTICS,
    speed_key,
)

__all__ = [
    "body_modes",
    "cell_name",
    "check_claim",
    "compare_with_paper",
    "critical_points",
    "hunting_line",
]


# --- comparison with the paper --------------------------------------------------------------


def _position(paper: float, b: dict) -> str:
    """Where the paper's value lies against the band ``b``: below, inside, above or unknown."""
    if b["median"] is None:
        return "unknown"
    if paper < b["p5"]:
        return "below"
    if paper > b["p95"]:
        return "above"
    return "inside"


def compare_with_paper(acceleration: dict) -> list[dict]:
    """One record per Table-2 cell: the paper's value against the Monte Carlo band.

    Args:
        acceleration: ``{quality: {speed: {point: {stat: band}}}}`` (bands as from
            :func:`railjax.analysis.stats.percentile_band`).

    Returns:
        Records ``{"quality", "speed", "point", "statistic", "paper", "median", "p5", "p95",
        "position", "inside", "median_over_paper"}`` in the order of the paper's table.

    Example:
        >>> b = {"median": 0.3, "p5": 0.2, "p95": 0.4}
        >>> acc = {"QN2": {v: {p: {"max": b, "rms": b} for p in POINTS} for v in ("100", "200")}}
        >>> rows = compare_with_paper(acc)
        >>> len(rows), rows[0]["position"], cell_name(rows[0])
        (12, 'inside', 'QN2 100 km/h, carbody centre, max')
    """
    rows = []
    for q, by_speed in PAPER_TABLE2.items():
        for v, by_point in by_speed.items():
            for p in POINTS:
                for s in STATISTICS:
                    paper, b = by_point[p][s], acceleration[q][v][p][s]
                    position = _position(paper, b)
                    rows.append(
                        {
                            "quality": q,
                            "speed": v,
                            "point": p,
                            "statistic": s,
                            "paper": paper,
                            **b,
                            "position": position,
                            "inside": position == "inside",
                            "median_over_paper": None
                            if b["median"] is None
                            else b["median"] / paper,
                        }
                    )
    return rows


def _claim_for(cells: dict, a: np.ndarray, paper: dict, s: str) -> dict:
    """The claim for one statistic ``s``: medians ``cells``, members ``a (n_ok, 3)``, the paper."""
    med = [cells[p][s]["median"] for p in POINTS]
    holds = None if None in med else bool(med[0] < med[1] and med[0] < med[2])
    frac = float(np.mean((a[:, 0] < a[:, 1]) & (a[:, 0] < a[:, 2]))) if a.size else None
    return {
        "holds_for_medians": holds,
        "fraction_of_seeds": frac,
        "holds_in_paper_table": bool(
            paper["centre"][s] < paper["front"][s] and paper["centre"][s] < paper["rear"][s]
        ),
    }


def check_claim(acceleration: dict, metrics, iq: int) -> dict:
    """The paper's claim (centre lower than above both bogies) in medians and per seed.

    Args:
        acceleration: the QN2 bands, ``acceleration["QN2"][speed][point][stat]``.
        metrics: the sweep's metrics, arrays shaped ``(quality, speed, seed, ...)``.
        iq: index of QN2 on the quality axis of ``metrics``.

    Returns:
        ``{"claim", "by_speed": {speed: {stat: {"holds_for_medians", "fraction_of_seeds",
        "holds_in_paper_table"}}}}`` over the non-diverged seeds.
    """
    out = {"claim": PAPER_CLAIM, "by_speed": {}}
    for iv, v in enumerate(SPEEDS_KMH):
        key = speed_key(v)
        ok = ~np.asarray(metrics.diverged[iq, iv], bool)
        out["by_speed"][key] = {
            s: _claim_for(
                acceleration["QN2"][key],
                np.asarray(getattr(metrics, field))[iq, iv, ok],  # (n_ok, 3)
                PAPER_TABLE2["QN2"][key],
                s,
            )
            for s, field in (("max", "acc_max"), ("rms", "acc_rms"))
        }
    return out


def hunting_line(mode_records: list[dict]) -> dict:
    """The hunting line: the least-damped bogie or wheelset mode of a modal analysis.

    The mode :func:`railjax.analysis.modes.hunting_frequency` picks (the same rule on the records of
    :func:`railjax.studies.paper.study.modal_analysis`).

    Returns:
        ``{"frequency_hz", "damping_ratio", "mode"}``, all ``None`` without such a mode.

    Example:
        >>> recs = [{"frequency_hz": 4.4, "damping_ratio": 0.07, "dominant": "bogie lateral"},
        ...         {"frequency_hz": 0.8, "damping_ratio": 0.01, "dominant": "carbody yaw"}]
        >>> hunting_line(recs)["frequency_hz"]
        4.4
    """
    cand = [r for r in mode_records if r["dominant"].startswith(("bogie", "wheelset"))]
    if not cand:
        return {"frequency_hz": None, "damping_ratio": None, "mode": None}
    r = min(cand, key=lambda r: r["damping_ratio"])
    return {"frequency_hz": r["frequency_hz"], "damping_ratio": r["damping_ratio"],
            "mode": r["dominant"]}  # fmt: skip


def body_modes(mode_records: list[dict]) -> dict[str, float | None]:
    """Frequencies [Hz] of the carbody lower sway, upper sway and yaw modes.

    Keyed as :data:`~railjax.studies.paper.scenario.BODY_MODES`: the least-damped mode of each
    label, ``None`` where there is none.

    Example:
        >>> body_modes([{"frequency_hz": 0.78, "damping_ratio": 0.1, "dominant": "carbody yaw"}])
        {'lower_sway': None, 'upper_sway': None, 'yaw': 0.78}
    """
    out: dict[str, float | None] = {}
    for key, label in BODY_MODES.items():
        cand = [r for r in mode_records if r["dominant"] == label]
        out[key] = min(cand, key=lambda r: r["damping_ratio"])["frequency_hz"] if cand else None
    return out


def critical_points(qn2: dict, *, bands: bool = True) -> dict[str, dict[str, str | None]]:
    """The floor point with the highest value of each statistic at each speed.

    Args:
        qn2: ``{speed: {point: {stat: band}}}`` (bands: the medians compare) or, with
            ``bands=False``, ``{speed: {point: {stat: value}}}`` (the paper's Table 2).
        bands: whether ``qn2`` holds bands (``True``) or plain values [m/s^2].

    Returns:
        ``{speed: {stat: point}}``; ``None`` where a median is missing.

    Example:
        >>> critical_points(PAPER_TABLE2["QN2"], bands=False)["200"]
        {'max': 'rear', 'rms': 'front'}
    """
    out: dict[str, dict[str, str | None]] = {}
    for v, by_point in qn2.items():
        out[v] = {}
        for s in STATISTICS:
            vals = {p: by_point[p][s]["median"] if bands else by_point[p][s] for p in POINTS}
            out[v][s] = None if None in vals.values() else max(POINTS, key=lambda p: vals[p])
    return out


def _variant_effect(var: dict, base: dict, v: str, p: str, s: str, paper: float) -> dict | None:
    """The effect of one sensitivity variant on one cell against the same-seed ``base`` band."""
    b = var["results"][v]["cells"][p][s]
    if b["median"] is None or base["median"] is None:
        return None
    err_base = abs(math.log(base["median"] / paper))
    err_var = abs(math.log(b["median"] / paper))
    return {
        "name": var["name"],
        "label": var["label"],
        "median": b["median"],
        "p5": b["p5"],
        "p95": b["p95"],
        "change_pct": 100.0 * (b["median"] / base["median"] - 1.0),
        "toward_paper": err_var < err_base,
        "closes_gap_pct": 100.0 * (1.0 - err_var / err_base) if err_base > 0 else 0.0,
        "paper_inside": bool(b["p5"] <= paper <= b["p95"]),
        "mechanism": var["mechanism"],
    }


def variant_effects(sens: dict, cell: dict) -> list[dict]:
    """Effect of each variant on one cell, sorted by how close it brings the median to the paper."""
    v, p, s, paper = cell["speed"], cell["point"], cell["statistic"], cell["paper"]
    base = sens["baseline"][v]["cells"][p][s]
    effects = [_variant_effect(var, base, v, p, s, paper) for var in sens["variants"]]
    effects = [e for e in effects if e is not None]
    effects.sort(key=lambda e: -e["closes_gap_pct"])
    return effects


# --- Markdown helpers -----------------------------------------------------------------------


def fmt(x, nd: int = 3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def bandstr(b: dict) -> str:
    if b["median"] is None:
        return "(all failed)"
    return f"{b['median']:.3f} [{b['p5']:.3f}, {b['p95']:.3f}]"


def stat_name(s: str) -> str:
    return "maximum" if s == "max" else "rms"


def point_header() -> list[str]:
    return [
        "| speed | quantity | " + " | ".join(POINT_NAMES[p] for p in POINTS) + " |",
        "|---|---|" + "---|" * len(POINTS),
    ]


def cell_name(c: dict) -> str:
    """``"QN2 100 km/h, carbody centre, max"``: the name of a Table-2 cell record."""
    return f"{c['quality']} {c['speed']} km/h, {POINT_NAMES[c['point']]}, {c['statistic']}"
