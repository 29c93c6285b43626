"""The sensitivity report (``xh-report sensitivity``): renders a :class:`~xh_dae.analysis.sensitivity.SensitivityData`.

The numbers come from :func:`xh_dae.analysis.sensitivity.compute_sensitivity`; this module turns
them into the page and its files and computes nothing of its own. Outputs
(:meth:`SensitivityReport.write`): ``index.html`` (self-contained, images embedded),
``sensitivity.csv`` (one row per sweep point and branch), ``map2d.csv`` (2-D maps), ``fig_*.png``,
``summary.json`` (:meth:`~xh_dae.analysis.sensitivity.SensitivityData.to_summary` plus the files
and figures) and ``params.toml``.

The page is long by nature (two models' method texts, five tables, up to six figures): the one
function that lays it out, :func:`build_sensitivity_report`, reads top to bottom as the page does.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .._version import __version__
from ..analysis.sensitivity.dae_point import ANGLE_NOISE_RAD, FD_ETA, TRUNCATION_FLAG
from ..analysis.sensitivity.data import SensitivityData
from ..analysis.sensitivity.fd import ROOT_XTOL
from ..analysis.sensitivity.sweep import EVENT_MERGE_RTOL, EVENT_RTOL, EVENT_RTOL_INTEGRATED
from ..io import atomic_path, write_csv, write_json, write_text
from ..parameters import SPECS, to_toml
from ..physics.rodload import API618_MIN_REVERSAL_DEG, API618_MIN_REVERSE_PEAK_PERCENT
from ..plotting import sensitivity as ps
from .html import HtmlReport

log = logging.getLogger(__name__)

#: angle window of the "zoom near 180°" figure [deg]
ZOOM_WINDOW_DEG = (150.0, 210.0)

#: the DAE's method, its switches and the speed's dependence on k in a few sentences
METHOD_TEXT = (
    "dθ_j/dk by automatic differentiation: IDAS forward sensitivities of the DAE w.r.t. k and the implicit-function "
    "theorem on the event condition — the sign change of the guide multiplier, F_n(t; k) = 0, for the bilateral guide; "
    "the lift-off, where the penetration of the guide being left falls through zero, δ(t; k) = 0, for the contact "
    "guide: dt_j/dk = −(∂g/∂k)/ġ, with ∂g/∂k interpolated between output points by the same cubic Hermite "
    "interpolant (exact slopes) that locates the root; then θ = ω t, dθ/dk = ω dt/dk + t ∂ω/∂k")
SWITCH_TEXT = ("Jumps flagged 'near switch' are excluded from the target: where the event sequence differs at k ± h "
               "or at a neighbouring sweep point (a birth/death of jumps within one step, or for the contact guide a "
               "bounce appearing or vanishing, so that θ_j(k) is not smooth there), or where the estimated FD "
               f"truncation error next to a fold exceeds {TRUNCATION_FLAG:g}.")
OMEGA_TEXT = ("ω's dependence on k (k = speed_rpm): the FD runs use the nominal run's output times, so the "
              "interpolation nodes are fixed and dθ/dk = ω dt/dk + t ∂ω/∂k.")


def column_names(param: str, unit: str) -> dict:
    """The CSV/table column labels (units in brackets) for a sweep of ``param``."""
    per = f"deg/{unit}" if unit and unit != "-" else "deg"
    return {
        "value": f"{param} [{unit or '-'}]",
        "branch": "branch",
        "direction": "direction",
        "theta": "theta [deg]",
        "ad": f"dtheta_dk AD [{per}]",
        "fd": f"dtheta_dk FD [{per}]",
        "h": f"FD step [{unit or '-'}]",
        "rel": "rel diff [-]",
        "F_n": "F_n at root [N]",
        "count": "jumps per revolution [-]",
        "reversal": "rod-load reversal [deg]",
        "reverse_pct": "peak reverse load [%]",
        "status": "status",
        "error": "error",
    }


def sensitivity_table(data: SensitivityData):
    """One row per sweep point and branch (``sensitivity.csv``); SI units, angles in degrees.

    A sweep point without jumps gives one row with ``status`` = ``no jumps``; a failed point one
    row with ``status`` = ``failed`` and its error message; a jump whose FD could not be formed
    has ``status`` = ``fd failed``; a jump flagged near a switch (point models that flag them, the
    DAE) ``near switch``, with the reason in ``error``.
    """
    c = column_names(data.param, data.unit)
    j = data.jumps
    letter = np.full(j.theta.size, "", dtype=object)
    for br in data.branches:
        letter[br.jump] = br.letter
    rows = []
    starts = np.searchsorted(j.index, np.arange(data.values.size + 1))
    for k, v in enumerate(data.values):
        rl_rev = data.rod_load["reversal_deg"][k]
        rl_pct = data.rod_load["peak_reverse_percent"][k]
        common = {c["value"]: float(v), c["count"]: int(data.counts[k]) if data.ok[k] else None,
                  c["reversal"]: float(rl_rev), c["reverse_pct"]: float(rl_pct)}
        blank = {c[x]: None for x in ("branch", "direction", "theta", "ad", "fd", "h", "rel", "F_n")}
        if not data.ok[k]:
            rows.append({**common, **blank, c["status"]: "failed", c["error"]: data.errors[k] or ""})
            continue
        if starts[k] == starts[k + 1]:
            rows.append({**common, **blank, c["status"]: "no jumps", c["error"]: ""})
            continue
        for i in range(starts[k], starts[k + 1]):
            fd_ok = bool(np.isfinite(data.fd[i]))
            near = bool(data.near_switch[i])
            status = "near switch" if near else "ok" if fd_ok else "fd failed"
            error = data.switch_reason[i] if near else "" if fd_ok else \
                "no sign change of F_n around the predicted root at k ± h"
            rows.append({**common, c["branch"]: letter[i], c["direction"]: "up" if j.direction[i] > 0 else "down",
                         c["theta"]: math.degrees(j.theta[i]), c["ad"]: math.degrees(j.dtheta_dk[i]),
                         c["fd"]: math.degrees(data.fd[i]), c["h"]: float(data.fd_step[i]),
                         c["rel"]: float(data.rel[i]), c["F_n"]: float(j.F_n[i]),
                         c["status"]: status, c["error"]: error})
    order = [c[x] for x in ("value", "branch", "direction", "theta", "ad", "fd", "h", "rel", "F_n", "count",
                            "reversal", "reverse_pct", "status", "error")]
    return pd.DataFrame(rows, columns=order)


def map2d_table(data: SensitivityData):
    """One row per point of the 2-D map (``map2d.csv``)."""
    m = data.map2d
    rows = []
    err = {(i2, i1): e for i2, i1, e in m.errors}
    for i2, w in enumerate(m.values2):
        for i1, v in enumerate(data.values):
            e = err.get((i2, i1))
            rows.append({f"{data.param} [{data.unit or '-'}]": float(v), f"{m.param2} [{m.unit2 or '-'}]": float(w),
                         "jumps per revolution [-]": int(m.counts[i2, i1]) if m.counts[i2, i1] >= 0 else None,
                         f"theta {m.letter} [deg]": math.degrees(m.theta[i2, i1]),
                         "status": "failed" if e else "ok", "error": e or ""})
    return pd.DataFrame(rows)


def rod_load_rows(data: SensitivityData) -> list[dict]:
    """One row per sweep point of the rod-load reversal table."""
    rl = data.rod_load
    u = data.unit or "-"
    return [{f"{data.param} [{u}]": float(v), "compression [deg]": float(rl["compression_deg"][k]),
             "tension [deg]": float(rl["tension_deg"][k]), "reversal [deg]": float(rl["reversal_deg"][k]),
             "peak compression [N]": float(rl["peak_compression_N"][k]),
             "peak tension [N]": float(rl["peak_tension_N"][k]),
             "peak reverse load [%]": float(rl["peak_reverse_percent"][k]),
             "meets API 618": ("–" if not np.isfinite(rl["meets_api618"][k]) else
                               "yes" if rl["meets_api618"][k] else "no")}
            for k, v in enumerate(data.values)]


@dataclass
class SensitivityReport:
    """The rendered sensitivity report, held in memory until :meth:`write`.

    Attributes
    ----------
    page
        The :class:`~xh_dae.reports.html.HtmlReport`.
    images
        File name -> PNG bytes (the same images as embedded in the page).
    tables
        File name -> pandas DataFrame (``sensitivity.csv``, ``map2d.csv``).
    summary
        Every number the page states (``summary.json``).
    params_toml
        The resolved parameter set (``params.toml``).
    footer
        Last line of the page.
    """

    page: object
    images: dict
    tables: dict
    summary: dict
    params_toml: str
    footer: str

    def write(self, out_dir) -> dict:
        """Write PNGs, CSVs, ``params.toml``, ``summary.json`` and, last, ``index.html`` (all atomic)."""
        out = Path(out_dir)
        for name, png in self.images.items():
            with atomic_path(out / name) as tmp:
                tmp.write_bytes(png)
        for name, df in self.tables.items():
            write_csv(out / name, df, float_format="%.17g")
        write_text(out / "params.toml", self.params_toml)
        summary = {**self.summary, "output_dir": str(out)}
        write_json(out / "summary.json", summary)
        self.page.write(out / "index.html", footer=self.footer)
        log.debug("wrote the sensitivity report to %s", out)
        return summary


def _param_rows(params, swept: dict) -> list[dict]:
    rows = []
    for name, s in SPECS.items():
        v = params[name]
        if isinstance(v, bool):
            v = "true" if v else "false"
        rows.append({"name": name, "value": v, "unit": s.unit or "–",
                     "swept": swept.get(name, ""), "description": s.description})
    return rows


def _mark_near_switch(fig, data: SensitivityData) -> None:
    """Grey crosses on the relative-difference panel at the jumps flagged near a switch."""
    scale, _ = ps.display_unit(data.unit)
    bx = fig.axes[1]
    sel = np.nonzero(data.near_switch & np.isfinite(data.rel))[0]
    if sel.size:
        bx.semilogy(data.values[data.jumps.index[sel]] * scale, np.maximum(data.rel[sel], 1e-17), "x", color="0.4",
                    ms=6, mew=1.2, label="near switch (excluded)")
        bx.legend(fontsize=7.5, loc="best", ncol=3)


def _dae_texts(data: SensitivityData) -> dict:
    """The DAE model's sentences for the report: method, FD step, switches, notes."""
    st = data.dae_statistics()
    o = st["options"]
    guide = o["guide"]
    what = ("the sign changes of the guide multiplier F_n (bilateral guide, y3 = −d held: the paper's model)"
            if guide == "bilateral" else
            "the lift-offs of the guide-to-guide jumps (contact guide with clearance: the crank angle where the "
            "penetration of the guide being left falls through zero)")
    compiled = st["all_compiled"]
    eta, eta_min = FD_ETA[guide]
    fd = (f"FD step h = clip({eta:g} · min(|δ|, S), {eta_min:g} S, {eta:g} S) per sweep point, δ the distance to the "
          "nearest fold from the normal form of the event signal at each root, δ ≈ H_t²/(2 H_tt H_k), S the sweep "
          "scale; two plain runs at k ± h on the nominal run's output times and from its initial guess")
    notes = [
        f"DAE: guide {guide}, {o['rod_modes']} Rayleigh–Ritz rod functions, {o['cycles']} revolutions from the "
        f"quasi-static start (the last one analysed), {o['points_per_rev']} output points per revolution, IDAS rtol "
        f"{o['rtol']:g}, atol {o['atol']:g}" + ("" if compiled is None else
                                                 f", {'compiled' if compiled else 'interpreted'} code")
        + f"; {st['libraries_compiled_during_sweep']} libraries compiled during the sweep (the others loaded from "
        "the disk cache).",
        "Jump angles: " + what + "; located on the cubic Hermite interpolant of the event signal and its exact "
        "time derivative between output points.",
        METHOD_TEXT + ".",
        SWITCH_TEXT,
        "Relative difference |AD − FD| / max(|AD|, |FD|, r/target), r = ε/(2h) the resolution of the FD with the "
        f"angle noise ε = {ANGLE_NOISE_RAD:g} rad of a run (measured): a smaller derivative cannot be "
        "checked to the target by this FD (e.g. of a jump that does not depend on k, where both derivatives are "
        "noise).",
    ]
    if data.param == "speed_rpm":
        notes.append(OMEGA_TEXT)
    return {
        "intro": f"How the jump angles θ_j — here {what} — move when {data.param} changes, computed with the DAE "
                 "model (CasADi/IDAS, Rayleigh–Ritz rod). Each jump is followed along the sweep as a branch; "
                 + METHOD_TEXT + "; checked against central finite differences of two more simulations per "
                 "point. Where the number of jumps per revolution changes, branches are born or die, located by "
                 "multisection on the jump count of DAE runs.",
        "roots": f"{'sign changes of F_n' if guide == 'bilateral' else 'lift-offs'} of the DAE's last revolution, "
                 f"Hermite interpolation between {o['points_per_rev']} output points per revolution",
        "fd": fd,
        "ad_fd": "The central difference (θ(k + h) − θ(k − h))/2h differences the same Hermite-interpolated angle "
                 "the AD differentiates, from two runs without sensitivities at k ± h on the nominal run's output "
                 "times and from its initial guess. Its truncation error grows like (h/δ)²/8 as a fold at distance "
                 "δ is approached, its noise like ε/(h |dθ/dk|) with ε the integration error of an angle; " + fd
                 + ". " + SWITCH_TEXT,
        "notes": notes,
    }
def build_sensitivity_report(data: SensitivityData, dpi: float = 110, command: str | None = None
                             ) -> SensitivityReport:
    """Draw the figures and assemble page, tables and summary in memory (nothing is written)."""
    p, param, unit = data.params, data.param, data.unit
    command = command or f"xh-report sensitivity --param {param}"
    scale, dunit = ps.display_unit(unit)
    disp = (lambda v: f"{v * scale:.6g} {dunit}") if dunit and dunit != "-" else (lambda v: f"{v:.6g}")
    vals, S = data.values, data.scale
    c = column_names(param, unit)
    s = data.to_summary()
    mx, rl = s["ad_vs_fd"], s["rod_load"]
    quasi = data.model == "quasi-static"
    target = data.target
    dae = _dae_texts(data) if not quasi else None

    rep = HtmlReport(f"Sensitivity of the jump angles to {param}",
                     subtitle=f"xh-dae {__version__} · {data.model} model · parameter set \"{p.name}\" · "
                              f"{param} from {disp(vals[0])} to {disp(vals[-1])} ({vals.size} points, {data.how})",
                     dpi=dpi)
    if quasi:
        rep.paragraph(
            f"How the jump angles θ_j — the crank angles where the guide normal force F_n changes sign and the "
            f"crosshead is pushed from one guide to the other — move when {param} changes, computed with the "
            f"{data.model} model. Each jump is followed along the sweep as a branch; dθ_j/dk is computed by automatic "
            "differentiation (implicit-function theorem on F_n(θ, k) = 0, dθ/dk = −(∂F_n/∂k)/(∂F_n/∂θ), partial "
            "derivatives by CasADi) and checked against central finite differences; where the number of jumps per "
            "revolution changes, two jumps are born or die together, located by bisection (multisection) on the root "
            "count and Newton's method on the fold condition F_n = ∂F_n/∂θ = 0.")
    else:
        rep.paragraph(dae["intro"])

    # -------------------------------------------------------------- summary
    rep.heading("Summary", id="summary")
    ev_txt = [f"{e.kind} of branches {'/'.join(e.branches) or '?'} at {param} = {e.value:.12g} {unit} "
              f"({disp(e.value)}), crank angle {math.degrees(e.theta):.4f}°: {e.count_below} → {e.count_above} "
              f"jumps per revolution" for e in data.events]
    n_fail = s["points"]["failed"]
    c_lo, c_hi = data.count_range()
    bullets = [
        f"{len(data.branches)} branches ({', '.join(b.letter for b in data.branches)}); "
        f"{c_lo}–{c_hi} jumps per revolution over the sweep.",
        *(ev_txt or ["No birth or death of branches inside the sweep."]),
        (f"AD vs central FD: largest relative difference {mx['max']:.2e} (branch {mx['branch']} at {param} = "
         f"{disp(mx['value'])}) over {mx['n_compared']} jumps; target ≤ {target:g} — "
         f"{'met' if mx['max'] <= target else 'NOT met'}." if mx["n_compared"] else
         "No FD comparison available.")
        + (f" {mx['n_near_switch']} jumps near a switch are excluded (status 'near switch' in sensitivity.csv; "
           f"largest relative difference including them {mx['max_incl_near_switch']:.2e})."
           if data.flags_switches and mx.get("n_near_switch") else ""),
        (f"API 618 rod-load reversal: {rl['reversal_deg_min']:.1f}°–{rl['reversal_deg_max']:.1f}° of reversal, "
         f"peak reverse load {rl['peak_reverse_percent_min']:.1f}–{rl['peak_reverse_percent_max']:.1f} %"
         f" of the peak load (minimums {API618_MIN_REVERSAL_DEG:g}° and {API618_MIN_REVERSE_PEAK_PERCENT:g} %)."),
        f"Sweep computed {data.runner.get('mode', data.how)}"
        + (f" with {data.runner['workers']} workers" if data.how == "per point" else "")
        + (f"; {n_fail} of {vals.size} points failed (status 'failed' in sensitivity.csv)." if n_fail
           else "; no point failed."),
    ]
    rep.bullets(bullets)
    if data.notes or data.range_text or dae:
        rep.bullets(([f"Range: {data.range_text}."] if data.range_text else []) + data.notes
                    + (dae["notes"] if dae else []), cls="note")

    # -------------------------------------------------------------- branches and events
    rep.heading("Branches, births and deaths", id="branches-section")
    brs = s["branches"]
    rep.table([{"branch": b["branch"], "direction": b["direction"], f"from [{unit}]": b["from"],
                f"to [{unit}]": b["to"], "points": b["n_points"], "θ first [deg]": b["theta_first_deg"],
                "θ last [deg]": b["theta_last_deg"], "max rel diff AD/FD [-]": b["max_rel_diff_ad_fd"]}
               for b in brs], id="branches", caption="Branches over the sweep (θ unwrapped along each branch)",
              formats={f"from [{unit}]": "{:.6g}", f"to [{unit}]": "{:.6g}", "θ first [deg]": "{:.4f}",
                       "θ last [deg]": "{:.4f}", "max rel diff AD/FD [-]": "{:.2e}"})
    ev_rows = [{"event": e.kind, "branches": "/".join(e.branches) or "?", f"{param} [{unit}]": e.value,
                f"{param} [{dunit}]": e.value * scale, "angle [deg]": math.degrees(e.theta),
                "jumps below": e.count_below, "jumps above": e.count_above,
                "bracket rel width [-]": e.rel_width, "method": e.method, "fold residual [-]": e.fold_residual}
               for e in data.events]
    if ev_rows:
        rep.table(ev_rows, id="events",
                  caption=(f"Where branches are born or die: {param} located by multisection on the root count to "
                           f"{EVENT_RTOL:g} relative, then Newton on F_n = ∂F_n/∂θ = 0" if quasi else
                           f"Where branches are born or die: {param} located by multisection on the jump count of "
                           f"DAE runs to {EVENT_RTOL_INTEGRATED:g} relative (brackets within {EVENT_MERGE_RTOL:g} "
                           "merged: at a fold the count of an integration flickers with its error). The count is "
                           "that of the output grid's Hermite interpolant of the event signal, so the value carries "
                           "its interpolation error too: 8e-9 relative at 360 points per revolution, 6e-6 at 90, "
                           "measured against the quasi-static model (bilateral, static rod)"),
                  formats={f"{param} [{unit}]": "{:.15g}", f"{param} [{dunit}]": "{:.12g}",
                           "angle [deg]": "{:.6f}", "bracket rel width [-]": "{:.1e}", "fold residual [-]": "{:.1e}"})
    else:
        rep.paragraph("The number of jumps per revolution does not change over the sweep.")

    # -------------------------------------------------------------- figures
    rep.heading("Figures", id="figures")
    images, figures = {}, []

    def add(file, fig, caption):
        blk = rep.figure(fig, caption, id=file.removesuffix(".png"))
        images[file] = blk.png
        figures.append({"file": file, "caption": caption, "id": blk.id, "bytes": len(blk.png)})

    ev_short = "; ".join(f"{e.kind} of {'/'.join(e.branches)} at {disp(e.value)}" for e in data.events) or \
        "no births or deaths in the sweep"
    add("fig_branches.png",
        ps.plot_branches(vals, data.branches, data.events, data.counts, param, unit,
                         f"Jump angles vs {param}", valid=data.ok),
        f"Jump angles θ_j({param}) of every branch (top; "
        + (f"roots of F_n refined to {ROOT_XTOL:g} rad" if quasi else dae["roots"])
        + f") and the number of jumps per revolution (bottom). ✱ and dashed lines: {ev_short}.")
    add("fig_zoom_180.png",
        ps.plot_branches(vals, data.branches, data.events, data.counts, param, unit,
                         f"Jump angles vs {param}: zoom near 180°", window_deg=ZOOM_WINDOW_DEG, valid=data.ok),
        f"Zoom of the previous figure onto the branches near the crank-end dead centre "
        f"({ZOOM_WINDOW_DEG[0]:g}°–{ZOOM_WINDOW_DEG[1]:g}°, the paper's Fig 9 region).")
    per = [data.branch_arrays(br) for br in data.branches]
    fig_check = ps.plot_sensitivity_check(vals, data.branches, [a["ad"] for a in per], [a["fd"] for a in per],
                                          [a["rel"] for a in per], data.events, param, unit, target,
                                          f"dθ/d{param}: AD vs central finite differences")
    if data.near_switch.any():
        _mark_near_switch(fig_check, data)
    add("fig_sensitivity_ad_fd.png", fig_check,
        f"Top: dθ_j/d{param} by AD (implicit-function theorem, lines) and by central finite differences (circles, "
        f"every few points). Bottom: their relative difference |AD − FD| / max(|AD|, |FD|) against the target "
        + (f"{target:g}. FD step h = clip(1e-4 · min(|δ|, S), 1e-7 S, 1e-4 S), with δ the distance to the nearest "
           f"fold from the fold normal form δ ≈ F_θ²/(2 F_θθ F_k) and S = {S:.6g} {unit} the sweep "
           "scale; dθ/dk grows without bound at a fold." if quasi else
           f"{target:g} ({dae['fd']}; S = {S:.6g} {unit}). Grey crosses: jumps near a switch, "
           "excluded from the target."))
    add("fig_rod_load.png",
        ps.plot_rod_load(vals, data.rod_load["reversal_deg"], data.rod_load["peak_reverse_percent"], param, unit,
                         f"API 618 rod-load reversal vs {param}", data.events),
        "API 618 rod-load reversal of the combined gas + inertia load at the crosshead pin along the sweep"
        + ("" if quasi else " (the DAE's conrod force F_x on the output grid, crossings on the local cubic)")
        + ": degrees of crank angle of the shorter load direction (top) and the peak reverse load as % of the peak "
        f"load (bottom), with the API 618 minimums ({API618_MIN_REVERSAL_DEG:g}°, "
        f"{API618_MIN_REVERSE_PEAK_PERCENT:g} %).")
    m = data.map2d
    if m is not None:
        add("fig_map_jumps.png",
            ps.plot_map_counts(vals, m.values2, np.where(m.counts >= 0, m.counts, np.nan), param, unit, m.param2,
                               m.unit2, f"Jumps per revolution over ({param}, {m.param2})"),
            f"Number of jumps per revolution over the 2-D sweep of {param} ({vals.size} values) and {m.param2} "
            f"({m.values2.size} values).")
        add(f"fig_map_branch_{m.letter}.png",
            ps.plot_map_angle(vals, m.values2, m.theta, m.letter, param, unit, m.param2, m.unit2,
                              f"Jump angle {m.letter} over ({param}, {m.param2})"),
            f"Angle of jump {m.letter} over the 2-D sweep (grey where branch {m.letter} does not exist). Names are "
            f"carried from the 1-D sweep along {m.param2}, then along each row of {param}.")

    # -------------------------------------------------------------- numbers
    rep.heading("AD vs finite differences", id="ad-fd")
    if quasi:
        rep.paragraph(
            f"For each jump the central difference (θ(k + h) − θ(k − h))/2h uses roots refined to {ROOT_XTOL:g} rad "
            "(the round-off floor of F_n) in brackets around θ ± h dθ/dk. Its truncation error grows like (h/δ)² as a "
            "fold at distance δ is approached, its round-off like 1e-14 rad/(h |dθ/dk|); hence the step "
            "h = clip(1e-4 · min(|δ|, S), 1e-7 S, 1e-4 S) with δ from the fold normal form and S the sweep scale "
            f"({S:.6g} {unit}).")
    else:
        rep.paragraph(dae["ad_fd"] + f" S = {S:.6g} {unit}.")
    rows = sensitivity_table(data)
    fmt = {c["value"]: "{:.10g}", c["theta"]: "{:.8f}", c["ad"]: "{:.10g}", c["fd"]: "{:.10g}", c["h"]: "{:.3g}",
           c["rel"]: "{:.2e}", c["F_n"]: "{:.2e}", c["reversal"]: "{:.3f}", c["reverse_pct"]: "{:.3f}"}
    rep.table(rows.drop(columns=[c["reversal"], c["reverse_pct"]]), id="numbers", formats=fmt,
              caption="Every sweep point and branch (the content of sensitivity.csv; SI units, angles in degrees)")
    rep.heading("Rod-load reversal", id="rod-load-section")
    rep.table(rod_load_rows(data), id="rod-load", caption="API 618 rod-load reversal at every sweep point",
              formats={f"{param} [{unit or '-'}]": "{:.10g}", "compression [deg]": "{:.3f}", "tension [deg]": "{:.3f}",
                       "reversal [deg]": "{:.3f}", "peak compression [N]": "{:.1f}", "peak tension [N]": "{:.1f}",
                       "peak reverse load [%]": "{:.3f}"})
    tables = {"sensitivity.csv": rows}
    table_ids = ["branches"] + (["events"] if ev_rows else []) + ["numbers", "rod-load"]
    if m is not None:
        rep.heading("2-D map", id="map2d-section")
        mrows = [{f"{m.param2} [{m.unit2 or '-'}]": r["value2"], "jumps min": r["jumps_min"],
                  "jumps max": r["jumps_max"],
                  f"θ {m.letter} min [deg]": None if r["theta_min"] is None else math.degrees(r["theta_min"]),
                  f"θ {m.letter} max [deg]": None if r["theta_max"] is None else math.degrees(r["theta_max"]),
                  f"points with {m.letter}": r["n_points"]} for r in m.row_summary()]
        rep.table(mrows, id="map2d",
                  caption=f"2-D map per value of {m.param2} (every grid point is in map2d.csv)",
                  formats={f"{m.param2} [{m.unit2 or '-'}]": "{:.6g}", f"θ {m.letter} min [deg]": "{:.4f}",
                           f"θ {m.letter} max [deg]": "{:.4f}"})
        tables["map2d.csv"] = map2d_table(data)
        table_ids.append("map2d")

    rep.heading("Parameters", id="parameters-section")
    swept = {param: f"{vals[0]:.6g} … {vals[-1]:.6g} ({vals.size})"}
    if m is not None:
        swept[m.param2] = f"{m.values2[0]:.6g} … {m.values2[-1]:.6g} ({m.values2.size})"
    rep.table(_param_rows(p, swept), header=["name", "value", "unit", "swept", "description"], id="parameters",
              caption=f"Parameter set \"{p.name}\" (SI units); the swept parameters take the values shown")
    table_ids.append("parameters")
    rep.heading("Files and reproduction", id="reproduce")
    links = " · ".join(f'<a href="{f}">{f}</a>' for f in [*tables, "summary.json", "params.toml"])
    rep.raw(f"<p>Data next to this page: {links}.</p>")
    rep.paragraph(f"Command: {command}. Use --params params.toml to rerun with the same parameter set.")

    notes = s["notes"] + (dae["notes"] if dae else [])
    summary = {
        "report": "sensitivity",
        **s,
        "notes": notes,
        "figures": figures,
        "tables": table_ids,
        "files": [*images, *tables, "summary.json", "params.toml", "index.html"],
        "timings_s": data.timings,
        "index": "index.html",
        "dpi": dpi,
        "xh_dae_version": __version__,
        "command": command,
    }
    return SensitivityReport(rep, images, tables, summary, to_toml(p), f"xh-dae {__version__} · {command}")
