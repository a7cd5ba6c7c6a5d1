"""The paper study's report as Markdown: the tables and text of ``report.md``."""

from __future__ import annotations

from railjax.analysis.comfort import NMV_SCALE
from railjax.common import jsonio
from railjax.common.units import SPEED_MAX_KMH
from railjax.solve.integrate import POINTS
from railjax.studies.paper.profile import profile_markdown
from railjax.studies.paper.report import (
    bandstr,
    cell_name,
    fmt,
    point_header,
    stat_name,
    variant_effects,
)
from railjax.studies.paper.scenario import (
    BODY_MODES,
    MODE_MAX_HZ,
    PAPER_CLAIM,
    PAPER_HUNTING_HZ,
    PAPER_TABLE2,
    PAPER_U_LIMIT_MM,
    POINT_NAMES,
    SPEEDS_KMH,
    STATISTICS,
    speed_key,
)
from railjax.studies.paper.stability import stability_markdown

__all__ = [
    "discussion_line",
    "render_assessment_markdown",
    "render_markdown",
    "render_validation_markdown",
]


# --- report.md, section by section ----------------------------------------------------------


def _md_intro(report: dict) -> list[str]:
    st = report["settings"]
    pv = st["preset_values"]
    gravity = "included" if st["include_gravity"] else "not included"
    changed = st.get("changed_from_reference") or []
    car = (
        f"preset `{st['preset']}`, unmodified"
        if not changed
        else f"preset `{st['preset']}`: {', '.join(changed)} differ from the reference preset"
    )
    provenance = (
        "The reference results are those of the unmodified preset; no parameter was changed "
        "to fit the paper."
        if not changed
        else f"These results are those of preset `{st['preset']}`, not of the paper's car as "
        f"stated: {', '.join(changed)} differ from the reference preset."
    )
    return [
        "# The published study (Dumitriu 2016, Part II) as a Monte Carlo\n",
        f"Car ({car}), tangent track with the ORE B176 "
        f"alignment scaled to UIC 518 levels for the {st['vmax_kmh']:g} km/h class{_scenario(st)} "
        f"(QN1 sigma = {st['sigmas_mm']['QN1']:.2f} mm, QN2 sigma = {st['sigmas_mm']['QN2']:.2f} "
        f"mm in the D1 band 3-25 m; synthesised wavelengths {st['lambda_band_m'][0]:g}-"
        f"{st['lambda_band_m'][1]:g} m), {st['n_seeds']} track realisations x "
        f"{st['length_m']:g} m evaluated after a {st['lead_in_m']:g} m lead-in, at "
        f"{', '.join(f'{v:g}' for v in st['speeds_kmh'])} km/h. Creep law "
        f"{st['options']['creep_law']}, floor depth h_floor = {pv['h_floor']:g} m "
        f"below the carbody centre of mass, kinematic floor acceleration "
        f"(gravity term g*roll_c {gravity}). "
        f"Conicity {pv['conicity']:g}, mu {pv['mu']:g}. "
        f"Statistics over the non-diverged seeds: median [5 %, 95 %] (numpy linear percentiles).\n",
        "The paper's values come from one track realisation of unstated length, so each of them "
        f"is one draw from a distribution like the bands below. {provenance} The sensitivity "
        "runs change one thing at a time and are reported as such."
        + (
            f" A second preset, `{report['validation']['presets']['identified']['preset']}`, "
            'runs beside it in the section "Identified preset (validation)"; every other '
            "section is the reference's."
            if report.get("validation")
            else ""
        )
        + "\n",
    ]


def _scenario(settings: dict) -> str:
    """`` (the track scenario of preset P: ...)`` where the study car's scenario applies."""
    sc = settings.get("scenario") or {}
    if not sc.get("applied"):
        return ""
    over = sc.get("overridden") or {}
    parts = []
    if sc.get("alignment_scale") is not None and "alignment_scale" not in over:
        parts.append(f"each level's sigma x alignment_scale = {sc['alignment_scale']:.4g}")
    if sc.get("band_m") is not None and "band_m" not in over:
        parts.append("its synthesised band")
    return f" with the track scenario of preset `{sc['preset']}` ({' and '.join(parts)})"


def _md_table2(report: dict) -> list[str]:
    acc = report["acceleration"]
    out = [
        "## Floor lateral acceleration on QN2 track beside the paper's Table 2 [m/s²]\n",
        "Each cell: paper | Monte Carlo median [p5, p95]; `*` marks a paper value outside "
        "the band.\n",
        *point_header(),
    ]
    comp = {(c["speed"], c["point"], c["statistic"]): c for c in report["comparison"]}
    for v in PAPER_TABLE2["QN2"]:
        for s in STATISTICS:
            cells = []
            for p in POINTS:
                c = comp[(v, p, s)]
                mark = "" if c["inside"] else " *"
                cells.append(f"{c['paper']:.2f}{mark} \\| {bandstr(acc['QN2'][v][p][s])}")
            out.append(f"| {v} km/h | {stat_name(s)} | " + " | ".join(cells) + " |")
    n_out = sum(not c["inside"] for c in report["comparison"])
    out.append(
        f"\n{n_out} of {len(report['comparison'])} paper values lie outside the 5-95 % band.\n"
    )
    return out


def _md_qn1(report: dict) -> list[str]:
    acc = report["acceleration"]
    out = ["## QN1 track [m/s²] (no Table-2 values to compare)\n", *point_header()]
    for v in acc["QN1"]:
        for s in STATISTICS:
            row = [bandstr(acc["QN1"][v][p][s]) for p in POINTS]
            out.append(f"| {v} km/h | {stat_name(s)} | " + " | ".join(row) + " |")
    return out + [""]


def _md_wheelsets(report: dict) -> list[str]:
    n = report["n_seeds"]
    out = [
        "## Wheelset displacement and run status\n",
        f"Max |u| per wheelset [mm], median (p95); flange contact at |u| = sigma/2 = "
        f"{report['half_clearance_mm']:g} mm.\n",
        "| quality | speed | wheelset 1 | 2 | 3 | 4 | flange contact | failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for q, by_v in report["acceleration"].items():
        for v in by_v:
            u = report["wheelset_max_u_mm"][q][v]
            cols = [
                f"{fmt(a, 2)} ({fmt(b, 2)})" for a, b in zip(u["median"], u["p95"], strict=True)
            ]
            out.append(
                f"| {q} | {v} km/h | " + " | ".join(cols) + f" | {report['n_flange_contact'][q][v]}"
                f"/{n} | {report['n_failed'][q][v]}/{n} |"
            )
    return out + [""]


def _band_or_dash(b: dict, scale: float = 1.0, nd: int = 2) -> str:
    if b["median"] is None:
        return "-"
    return f"{b['median'] * scale:.{nd}f} [{b['p5'] * scale:.{nd}f}, {b['p95'] * scale:.{nd}f}]"


def _scale_text() -> str:
    bounds = [b for b, _ in NMV_SCALE[:-1]]
    parts = [f"< {bounds[0]:g} {NMV_SCALE[0][1]}"]
    middle = zip(bounds[:-1], NMV_SCALE[1:-1], strict=True)
    parts += [f"{lo:g}-{hi:g} {lb}" for lo, (hi, lb) in middle]
    parts.append(f">= {bounds[-1]:g} {NMV_SCALE[-1][1]}")
    return ", ".join(parts)


_SAFETY_COLUMNS = (
    # (value key, limit key, header, digits)
    ("sum_y_2m_max_kn", "prudhomme_limit_kn", "ΣY_2m max [kN]", 1),
    ("y_over_q_2m_max", "y_over_q_limit", "(Y/Q)_2m max", 3),
    ("instability_rms_kn", "instability_limit_kn", "instability rms [kN]", 2),
)


def _md_assessment(report: dict) -> list[str]:
    comfort, safety = report.get("comfort"), report.get("safety")
    if not comfort or not safety:
        return []
    out = [
        "## Ride comfort and running behaviour (EN 12299, Sperling, EN 14363)\n",
        "Over the evaluated stretch, median [p5, p95] over the non-diverged seeds. N_MV is "
        "EN 12299's simplified mean comfort from the lateral term only (the model has no "
        "vertical or longitudinal motion, so it is a lower bound of the full index); scale "
        f"{_scale_text()}. Wz is Sperling's lateral ride index (1 very good ... 4.5 not "
        "acceptable). ΣY_2m and (Y/Q)_2m are the largest over the wheelsets and wheels of a "
        "run; the instability rms is that of ΣY band-passed at the hunting frequency f_h +- 2 "
        "Hz over 100 m windows. `-`: not computed (the evaluated stretch is shorter than one "
        "5 s block or the 100 m window, or every seed failed).\n",
        "| quality | speed | "
        + " | ".join(f"N_MV {POINT_NAMES[p]}" for p in POINTS)
        + " | "
        + " | ".join(f"Wz {POINT_NAMES[p]}" for p in POINTS)
        + " |",
        "|---|---|" + "---|" * (2 * len(POINTS)),
    ]
    for q, by_v in comfort.items():
        for v, c in by_v.items():
            row = [_band_or_dash(c[p]["nmv_y"]) for p in POINTS]
            row += [_band_or_dash(c[p]["wz_y"]) for p in POINTS]
            out.append(f"| {q} | {v} km/h | " + " | ".join(row) + " |")
    out += [
        "",
        "| quality | speed | "
        + " | ".join(f"{h} | limit" for _, _, h, _ in _SAFETY_COLUMNS)
        + " | f_h [Hz] |",
        "|---|---|" + "---|---|" * len(_SAFETY_COLUMNS) + "---|",
    ]
    over = []
    for q, by_v in safety.items():
        for v, sf in by_v.items():
            cols = []
            for key, lim_key, head, nd in _SAFETY_COLUMNS:
                b, lim = sf[key], sf[lim_key]
                cols.append(f"{_band_or_dash(b, nd=nd)} | {fmt(lim, nd)}")
                if b["p95"] is not None and lim is not None and b["p95"] > lim:
                    over.append(f"{q} {v} km/h {head}")
            cols.append(fmt(sf.get("hunting_hz"), 2))
            out.append(f"| {q} | {v} km/h | " + " | ".join(cols) + " |")
    verdict = (
        "95th percentile above its limit: " + "; ".join(over) + "."
        if over
        else "No 95th percentile exceeds its limit."
    )
    out.append(
        f"\n{verdict} EN 14363's limits on carbody accelerations are not applied (their values "
        "are still to be checked against the standard; docs/assessment.md §4), and no "
        "pass/fail is read off the comfort indices: those quantities are reported as values "
        "only.\n"
    )
    notes = report.get("assessment_notes") or []
    out += [f"- {n}" for n in notes]
    return out + [""]


def render_assessment_markdown(report: dict) -> str:
    """The comfort and running-behaviour section of ``report.md`` (empty without them).

    Reads ``report["comfort"]`` (``{quality: {speed: {point: {"nmv_y", "wz_y", ...}}}}``),
    ``report["safety"]`` (``{quality: {speed: {"sum_y_2m_max_kn", "prudhomme_limit_kn", ...}}}``,
    see :func:`railjax.studies.paper.study.assemble_report`) and ``report["assessment_notes"]``.

    Example:
        >>> b = {"median": 1.0, "p5": 0.9, "p95": 1.1}
        >>> none = {"median": None, "p5": None, "p95": None}
        >>> c = {p: {"nmv_y": none, "cc_y_max": none, "wz_y": b} for p in POINTS}
        >>> sf = {"sum_y_2m_max_kn": b, "prudhomme_limit_kn": 48.4, "y_over_q_2m_max": b,
        ...       "y_over_q_limit": 0.8, "instability_rms_kn": none,
        ...       "instability_limit_kn": 24.2, "hunting_hz": 4.4}
        >>> md = render_assessment_markdown({"comfort": {"QN2": {"200": c}},
        ...                                  "safety": {"QN2": {"200": sf}}})
        >>> "above its limit: QN2 200 km/h (Y/Q)_2m max." in md
        True
        >>> "| QN2 | 200 km/h | - | - | - | 1.00 [0.90, 1.10]" in md
        True
    """
    return "\n".join(_md_assessment(report))


def _md_claim(report: dict) -> list[str]:
    out = [
        "## The paper's claim: lower vibration at the carbody centre than above the bogies\n",
        f"The paper states that, in this scenario, {PAPER_CLAIM}. Checked on the medians and "
        "seed by seed (centre below both bogie points):\n",
    ]
    verdicts = {True: "holds", False: "does not hold", None: "cannot be checked"}
    for v, rec in report["claim_centre_lower"]["by_speed"].items():
        for s in STATISTICS:
            r = rec[s]
            frac = r["fraction_of_seeds"]
            frac = "-" if frac is None else f"{100 * frac:.0f} %"
            out.append(
                f"- QN2, {v} km/h, {s}: {verdicts[r['holds_for_medians']]} for the medians; "
                f"centre below both bogie points in {frac} of the seeds; in the paper's own "
                f"table: {'yes' if r['holds_in_paper_table'] else 'no'}."
            )
    return out + [""]


def _md_modes(report: dict) -> list[str]:
    out = ["## Modes of the linearised car and spectral peaks\n"]
    cs, cm = report["critical_speed_kmh"], report["critical_mode"]
    if cs is None:
        out.append(f"No linear critical speed found up to {SPEED_MAX_KMH:g} km/h.\n")
    else:
        out.append(
            f"Linear critical speed {cs:.0f} km/h ({cm['mode']}, {cm['frequency_hz']:.2f} Hz; "
            f"linear Kalker tangent at the centred point).\n"
        )
    out += ["| speed | f [Hz] | damping ratio | mode |", "|---|---|---|---|"]
    for v, recs in report["modes"].items():
        for r in recs:
            if r["frequency_hz"] <= MODE_MAX_HZ:
                out.append(
                    f"| {v} km/h | {r['frequency_hz']:.3f} | {r['damping_ratio']:.3f} | "
                    f"{r['dominant']} |"
                )
    out.append(
        "\nPeaks of the seed-averaged floor-acceleration PSD (sum of the three points), labelled "
        "by the nearest mode in frequency (a peak can also be a track-input or wheelbase-filter "
        "feature):\n"
    )
    for q, by_v in report["spectral_peaks_hz"].items():
        for v, pks in by_v.items():
            txt = "; ".join(
                f"{p['frequency_hz']:.2f} Hz ({p['mode']} {fmt(p['mode_frequency_hz'], 2)} Hz)"
                for p in pks
            )
            out.append(f"- {q}, {v} km/h: {txt or 'none found'}")
    return out + [""]


def _md_sensitivity(sens: dict) -> list[str]:
    out = [
        "## Sensitivity runs (QN2)\n",
        f"{sens['n_seeds']} seeds per variant (the first seeds of the reference sweep, same "
        f"track realisations), one change each; `ref` is the reference on the same seeds. "
        f"Medians [m/s²]; the record-length variant evaluates {sens['short_record_m']:g} m.\n",
    ]
    cells = [(v, p, s) for v in ("100", "200") for s in STATISTICS for p in POINTS]
    head = " | ".join(f"{v} {s} {p}" for v, p, s in cells)
    out.append(f"| variant | {head} | flange (100/200) |")
    out.append("|---|" + "---|" * (len(cells) + 1))
    paper = [f"{PAPER_TABLE2['QN2'][v][p][s]:.2f}" for v, p, s in cells]
    out.append("| paper | " + " | ".join(paper) + " | - |")
    rows = [("ref", sens["baseline"])] + [(x["label"], x["results"]) for x in sens["variants"]]
    for name, res in rows:
        vals = [fmt(res[v]["cells"][p][s]["median"]) for v, p, s in cells]
        fl = f"{res['100']['n_flange_contact']}/{res['200']['n_flange_contact']}"
        out.append(f"| {name} | " + " | ".join(vals) + f" | {fl} |")
    out.append("\nWhat each variant changes and why it matters:\n")
    for x in sens["variants"]:
        out.append(f"- **{x['label']}** (`{jsonio.dumps(x['change'])}`): {x['mechanism']}.")
    return out + [""]


def _md_discussion(report: dict) -> list[str]:
    sens = report.get("sensitivity")
    out = ["## Discussion of the paper values outside the 5-95 % band\n"]
    outside = [c for c in report["comparison"] if not c["inside"]]
    if not outside:
        out.append("Every paper value of Table 2 lies inside the Monte Carlo 5-95 % band.\n")
    out += [discussion_line(c, sens) for c in outside]
    out.append("")
    out.append(
        "General remarks. The bands are those of single realisations of "
        f"{report['settings']['length_m']:g} m; a value just outside them is what one realisation "
        "of another length or band would give, so the comparison is about systematic offsets "
        "(several cells off in the same direction), which point to a modelling choice or an "
        "unknown of the paper (conicity, floor height, accelerometer gravity term, synthesised "
        "wavelength band and record length), not to a single cell.\n"
    )
    return out


def _hz(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def _yes(x) -> str:
    return "-" if x is None else ("yes" if x else "no")


def _point(p) -> str:
    return "-" if p is None else POINT_NAMES[p]


def _wheelsets(blk: dict) -> str:
    u = blk["wheelset_max_u_200_mm"]
    return ", ".join(
        f"{fmt(m, 2)} ({fmt(q, 2)})" for m, q in zip(u["median"], u["p95"], strict=True)
    )


def _lead(blk: dict) -> str:
    la = blk["leading_above_trailing"]
    return "-" if la is None else f"bogie 1 {_yes(la[0])}, bogie 2 {_yes(la[1])}"


def _md_validation_head(val: dict) -> list[str]:
    a, b = val["presets"]["as_read"], val["presets"]["identified"]
    scale = b["scenario"].get("alignment_scale")
    scen = (
        f"QN1 and QN2 sigma x alignment_scale = {scale:.4g} "
        f"({b['sigmas_mm']['QN1']:.3f} and {b['sigmas_mm']['QN2']:.3f} mm in the D1 band)"
        if scale is not None
        else "the quality levels' sigmas unscaled"
    )
    off = (b.get("track_scenario") or {}).get("disabled")
    with_ = "with its scenario" if b["scenario"] else (
        "without its track scenario (switched off)" if off else "(no track scenario)"
    )  # fmt: skip
    changed = ", ".join(b["changed_from_reference"]) or "no value"
    head, _, body = val["note"].partition(": ")
    return [
        "## Identified preset (validation)\n",
        f"Preset `{b['preset']}` ({changed} changed from `{a['preset']}`) {with_}: "
        f"{scen}, synthesised band {b['lambda_band_m'][0]:g}-{b['lambda_band_m'][1]:g} m, over "
        f"the same {val['n_seeds']} seeds x {val['length_m']:g} m, qualities and speeds as the "
        f"reference (no sensitivity runs). The reference (as-read preset `{a['preset']}`) is "
        "the rest of this report.\n",
        f"**{head}.** {body[:1].upper()}{body[1:]}.\n",
    ]


def _outside_mark(c: dict) -> str:
    """`` *`` for a paper value below or above its band (nothing when no member is left)."""
    return " *" if c["position"] in ("below", "above") else ""


def _md_validation_table2(a: dict, b: dict) -> list[str]:
    out = [
        "### QN2 Table 2 (fitted) [m/s²]\n",
        "Median [p5, p95] over the seeds; `*` marks a paper value outside the band.\n",
        f"| speed | quantity | point | paper | {a['preset']} (as read) | {b['preset']} |",
        "|---|---|---|---|---|---|",
    ]
    ca = {(c["speed"], c["point"], c["statistic"]): c for c in a["comparison"]}
    cb = {(c["speed"], c["point"], c["statistic"]): c for c in b["comparison"]}
    for v in PAPER_TABLE2["QN2"]:
        for s in STATISTICS:
            for p in POINTS:
                x, y = ca[(v, p, s)], cb[(v, p, s)]
                ba = bandstr(a["acceleration"]["QN2"][v][p][s]) + _outside_mark(x)
                bb = bandstr(b["acceleration"]["QN2"][v][p][s]) + _outside_mark(y)
                out.append(
                    f"| {v} km/h | {stat_name(s)} | {POINT_NAMES[p]} | {x['paper']:.2f} | "
                    f"{ba} | {bb} |"
                )
    n = len(a["comparison"])
    out.append(
        f"\nPaper values inside the 5-95 % band: {a['n_inside']} of {n} (as read), "
        f"{b['n_inside']} of {n} (identified).\n"
    )
    return out


def _md_validation_200(a: dict, b: dict, paper: dict) -> list[str]:
    v200 = speed_key(SPEEDS_KMH[-1])
    lim = f"{PAPER_U_LIMIT_MM:g}"
    out = [
        f"### Wheelsets, hunting line and carbody modes at {v200} km/h (QN2)\n",
        f"Max |u| per wheelset [mm], median (p95); the paper: below {lim} mm (fitted), the "
        "leading wheelset of each bogie (1, 3) above the trailing one (2, 4). Frequencies [Hz] "
        "of the linearised car (its modal analysis, as in the modes section): the hunting line is "
        "the least-damped bogie or wheelset mode (fitted to the paper's "
        f"{PAPER_HUNTING_HZ:g} Hz); the carbody modes are not fitted.\n",
        f"| quantity | paper | {a['preset']} (as read) | {b['preset']} |",
        "|---|---|---|---|",
        f"| max \\|u\\| wheelsets 1-4 [mm] | < {lim} | {_wheelsets(a)} | {_wheelsets(b)} |",
        f"| every median below {lim} mm (every p95) | yes | {_yes(a['u_below_limit'])} "
        f"({_yes(a['u_p95_below_limit'])}) | {_yes(b['u_below_limit'])} "
        f"({_yes(b['u_p95_below_limit'])}) |",
        f"| leading above trailing (medians) | yes | {_lead(a)} | {_lead(b)} |",
        f"| hunting line [Hz] | about {PAPER_HUNTING_HZ:g} | "
        f"{_hz(a['hunting_200']['frequency_hz'])} | {_hz(b['hunting_200']['frequency_hz'])} |",
    ]
    for k, label in BODY_MODES.items():
        out.append(
            f"| {label} [Hz] | {paper['body_modes_hz'][k]:g} | {_hz(a['body_modes_200'][k])} | "
            f"{_hz(b['body_modes_200'][k])} |"
        )
    return out + [""]


def _md_validation_points(a: dict, b: dict, paper: dict) -> list[str]:
    text = paper["critical_points_text"]
    out = [
        "### Critical points (not fitted)\n",
        "The floor point with the highest median of each statistic, QN2. The paper's text: "
        f"above the {text['100']} bogie at 100 km/h, above the {text['200']} bogie at 200 "
        "km/h.\n",
        f"| speed | statistic | paper (text) | paper (Table 2) | {a['preset']} (as read) | "
        f"{b['preset']} |",
        "|---|---|---|---|---|---|",
    ]
    for v in PAPER_TABLE2["QN2"]:
        for s in STATISTICS:
            out.append(
                f"| {v} km/h | {stat_name(s)} | {_point(text.get(v))} | "
                f"{_point(paper['critical_points_table'][v][s])} | "
                f"{_point(a['critical_points'][v][s])} | {_point(b['critical_points'][v][s])} |"
            )
    return out + [""]


def _md_validation_qn1(a: dict, b: dict) -> list[str]:
    out = [
        "### QN1 track (not fitted) [m/s²]\n",
        f"| speed | quantity | point | {a['preset']} (as read) | {b['preset']} |",
        "|---|---|---|---|---|",
    ]
    for v in a["acceleration"]["QN1"]:
        for s in STATISTICS:
            for p in POINTS:
                out.append(
                    f"| {v} km/h | {stat_name(s)} | {POINT_NAMES[p]} | "
                    f"{bandstr(a['acceleration']['QN1'][v][p][s])} | "
                    f"{bandstr(b['acceleration']['QN1'][v][p][s])} |"
                )
    fails = [
        f"{blk['preset']} {q} {v} km/h: {n}"
        for blk in (a, b)
        for q, by_v in blk["n_failed"].items()
        for v, n in by_v.items()
        if n
    ]
    out.append(f"\nDiverged members (left out of the bands): {'; '.join(fails) or 'none'}.\n")
    return out


def _md_validation(val: dict) -> list[str]:
    a, b = val["presets"]["as_read"], val["presets"]["identified"]
    return [
        *_md_validation_head(val),
        *_md_validation_table2(a, b),
        *_md_validation_200(a, b, val["paper"]),
        *_md_validation_points(a, b, val["paper"]),
        *_md_validation_qn1(a, b),
    ]


def render_validation_markdown(report: dict) -> str:
    """The section "Identified preset (validation)" of ``report.md`` (empty without it).

    Reads ``report["validation"]`` (:func:`railjax.studies.paper.validation.validation_report`).
    """
    val = report.get("validation")
    return "\n".join(_md_validation(val)) if val else ""


def render_markdown(report: dict) -> str:
    """The report as Markdown (the tables beside the paper and the discussion)."""
    lines = [
        *_md_intro(report),
        *_md_table2(report),
        *_md_qn1(report),
        *_md_wheelsets(report),
        *_md_assessment(report),
        *_md_claim(report),
        *_md_modes(report),
    ]
    if report.get("validation"):
        lines += _md_validation(report["validation"])
    lines += stability_markdown(report)
    lines += profile_markdown(report)
    if report.get("sensitivity"):
        lines += _md_sensitivity(report["sensitivity"])
    lines += _md_discussion(report)
    return "\n".join(lines) + "\n"


def discussion_line(c: dict, sens: dict | None) -> str:
    """One Markdown bullet on a Table-2 cell ``c`` whose paper value lies outside the band.

    With sensitivity results ``sens``, it names the variants that move the median toward the
    paper (largest first, with the mechanism of the largest) and those that move it away.
    """
    head = (
        f"- **{cell_name(c)}**: paper {c['paper']:.2f} m/s² is {c['position']} the band "
        f"[{fmt(c['p5'])}, {fmt(c['p95'])}] (median {fmt(c['median'])}, median/paper "
        f"{fmt(c['median_over_paper'], 2)})."
    )
    if not sens:
        return head + " No sensitivity runs were made (run with sensitivity to attribute it)."
    effects = variant_effects(sens, c)
    toward = [e for e in effects if e["toward_paper"]]
    if not toward:
        return head + (
            " None of the variants moves the median toward the paper; the gap is not explained "
            "by the choices tested (it may be the paper's single realisation or a model difference "
            "not swept here)."
        )
    best = toward[0]
    parts = [
        f"{e['label']} {e['change_pct']:+.0f} % (median {e['median']:.3f}"
        + (", paper inside its band)" if e["paper_inside"] else ")")
        for e in toward[:3]
    ]
    away = [e for e in effects if not e["toward_paper"] and abs(e["change_pct"]) >= 5.0][:2]
    txt = head + " Toward the paper (vs the same-seed reference): " + "; ".join(parts) + "."
    txt += f" Largest effect: {best['label']}, closing {best['closes_gap_pct']:.0f} % of the "
    txt += f"(log) gap: {best['mechanism']}."
    if away:
        txt += " Away from it: " + "; ".join(f"{e['label']} {e['change_pct']:+.0f} %" for e in away)
        txt += "."
    return txt
