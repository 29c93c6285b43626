"""Reproduce the paper's figures (Figs 2, 4–9) from the quasi-static model, as PNGs and HTML.

We do not have the paper's images or its numbers; every figure is a *reconstruction* from
:class:`~xh_dae.models.quasi_static.QuasiStaticModel` with the given parameter set (the embedded
default by default), and is captioned as such. Two steps:

1. :func:`compute_paper_data` evaluates the model on a crank-angle grid for the parameter
   set's own subsidence, for a few subsidence *series* (the paper's three d values) and for
   d = 0, finds the jump angles (sign changes of F_n) of each, and follows the jumps over a
   sweep of d (the branches A, B, C, D of Fig 8, tracked by continuity, with the subsidence values
   where the number of jumps changes: :func:`xh_dae.analysis.branches.analyse_branches`, the
   same code as ``xh-report sensitivity``);
2. :func:`build_paper_report` draws the figures (:mod:`xh_dae.plotting.paper`) and assembles the
   page in memory; :meth:`PaperReport.write` then writes each figure as a PNG, ``index.html``
   (self-contained, images embedded), ``summary.json`` and ``params.toml``.

Jump letters follow the paper's Fig 7: at the parameter set's own subsidence the jumps of one
revolution are called A, B, C, ... in order of crank angle from 0°; at other d each jump keeps
the letter of the branch it lies on.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from .._version import __version__
from ..analysis.branches import Branch, analyse_branches, wrap_angle
from ..analysis.jumps import JumpAngles
from ..analysis.sensitivity.ranges import DEFAULT_SUBSIDENCE_MAX
from ..io import atomic_path, write_json, write_text
from ..models.quasi_static import QuasiStaticModel
from ..parameters import SPECS, to_toml
from ..physics.forces import QuasiStaticForces
from ..physics.kinematics import crosshead_position, dead_centres
from ..plotting import paper as pp
from .html import HtmlReport

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi

#: the paper's three subsidence series [m]
DEFAULT_SERIES = (0.05e-3, 0.10e-3, 0.15e-3)
#: upper end of the subsidence sweep of Fig 8(b) [m] (also the default of the sensitivity sweep)
DEFAULT_SWEEP_MAX = DEFAULT_SUBSIDENCE_MAX
#: crank-angle window of the zoom (Fig 9) [deg]
ZOOM_WINDOW_DEG = (170.0, 190.0)


# ---------------------------------------------------------------------------- gas phases
@dataclass
class GasPhase:
    """One phase of the head-end gas cycle between two crank angles [rad] (``end`` may exceed 2π)."""

    name: str
    start: float
    end: float


def gas_phases(params) -> list[GasPhase]:
    """The four phases of the head-end cycle: expansion, suction, compression, discharge.

    The phases change at the true dead centres θ_H, θ_C (:func:`~xh_dae.physics.kinematics.dead_centres`)
    and where the polytropic pressure reaches the suction or discharge pressure (valve opening)::

        suction opens:    p_out (S0 / (S0 + u))^m = p_in    ->  u = S0 ((p_out/p_in)^(1/m) − 1)
        discharge opens:  p_in ((S + S0)/(S0 + u))^m = p_out ->  u = (S + S0)(p_in/p_out)^(1/m) − S0

    with the piston travel u = x_H − x3(θ) monotone on each half, so each angle is one root.

    Parameters
    ----------
    params
        Parameter mapping.

    Returns
    -------
    list of GasPhase
        In cycle order starting at θ_H; a phase that does not occur (valve never opens) is
        omitted.
    """
    dc = dead_centres(params)
    p_in, p_out = params["suction_pressure"], params["discharge_pressure"]
    m, s0, stroke = params["polytropic_exponent"], params["clearance_length"], dc.stroke
    th_h, th_c = float(dc.theta_head), float(dc.theta_crank)

    def travel(t):
        return float(dc.x_head - crosshead_position(t, params))

    def angle_at(u, lo, hi):
        if u <= 0.0:
            return lo
        if u >= stroke:
            return hi
        return brentq(lambda t: travel(t) - u, lo, hi, xtol=1e-13)

    u_suction = s0 * ((p_out / p_in) ** (1.0 / m) - 1.0)
    th_s = angle_at(u_suction, th_h, th_c)
    u_discharge = (stroke + s0) * (p_in / p_out) ** (1.0 / m) - s0
    # travel decreases from the crank-end dead centre to the head-end one
    th_d = brentq(lambda t: travel(t) - u_discharge, th_c, th_h + TWO_PI, xtol=1e-13) \
        if 0.0 < u_discharge < stroke else (th_c if u_discharge >= stroke else th_h + TWO_PI)
    phases = [GasPhase("expansion", th_h, th_s), GasPhase("suction", th_s, th_c),
              GasPhase("compression", th_c, th_d), GasPhase("discharge", th_d, th_h + TWO_PI)]
    return [ph for ph in phases if ph.end - ph.start > 1e-12]


# ---------------------------------------------------------------------------- data
@dataclass
class SeriesCase:
    """Model output for one subsidence value.

    Attributes
    ----------
    subsidence
        d [m].
    forces
        :class:`~xh_dae.physics.forces.QuasiStaticForces` on :attr:`PaperData.theta`.
    theta_jump, direction, dtheta_dd
        Jump angles [rad], directions (+1 up, −1 down) and dθ/dd [rad/m].
    letters
        Branch letter of each jump (see module doc).
    """

    subsidence: float
    forces: QuasiStaticForces
    theta_jump: np.ndarray
    direction: np.ndarray
    dtheta_dd: np.ndarray
    letters: list[str]


@dataclass
class PaperData:
    """Everything the paper figures and tables show (SI units, angles in rad).

    Attributes
    ----------
    params
        The parameter set (its own subsidence is the "base" case of Figs 4, 6, 7).
    theta
        Crank-angle grid over one revolution, 0 … 2π inclusive [rad].
    base
        The parameter set's own subsidence.
    reference
        d = 0 (for the differences in Fig 2).
    series
        The subsidence series (Figs 2, 5, 8, 9 and the jump-angle table).
    sweep
        Jump angles over the sweep of d (Fig 8(b)).
    branches
        The jumps of the sweep followed by continuity (:class:`~xh_dae.analysis.branches.Branch`,
        named at the parameter set's own d).
    count_changes
        Subsidence values where the number of jumps per revolution changes: dicts ``value`` [m],
        ``count_below``, ``count_above`` (from the births/deaths of
        :func:`~xh_dae.analysis.branches.analyse_branches`: root-count multisection polished by
        Newton on the fold condition).
    phases
        Head-end gas-cycle phases of the base case.
    """

    params: object
    theta: np.ndarray
    base: SeriesCase
    reference: SeriesCase
    series: list[SeriesCase]
    sweep: JumpAngles
    branches: list[Branch]
    count_changes: list[dict]
    phases: list[GasPhase]


def _letter_of(branches: list[Branch], k: int, theta: float) -> str:
    best, gap = "?", math.inf
    for br in branches:
        hit = np.nonzero(br.k == k)[0]
        if hit.size:
            g = abs(float(wrap_angle(br.theta[hit[0]] - theta)))
            if g < gap:
                best, gap = br.letter, g
    return best


def compute_paper_data(params, series=DEFAULT_SERIES, sweep_max: float = DEFAULT_SWEEP_MAX,
                       n_sweep: int = 251, points_per_rev: int = 3600) -> PaperData:
    """Evaluate the quasi-static model for the paper figures.

    Parameters
    ----------
    params
        A validated :class:`~xh_dae.parameters.ParameterSet`.
    series
        Subsidence values [m] of the paper's series (each must give a valid parameter set).
    sweep_max
        The sweep of Fig 8(b) runs over d ∈ [0, ``sweep_max``] [m].
    n_sweep
        Number of evenly spaced sweep values (the base and series values are added to them).
    points_per_rev
        Crank-angle grid points per revolution for the curves.

    Returns
    -------
    PaperData

    Raises
    ------
    ParameterError
        If a series value or ``sweep_max`` makes the parameter set invalid (locked mechanism).
    """
    series = [float(d) for d in series]
    for d in [*series, sweep_max]:
        params.updated(subsidence=d)  # validates: raises ParameterError (exit code 2)
    d_base = float(params["subsidence"])
    theta = np.linspace(0.0, TWO_PI, int(points_per_rev) + 1)

    sweep_vals = np.unique(np.concatenate([np.linspace(0.0, sweep_max, int(n_sweep)), series, [d_base]]))
    model = QuasiStaticModel(params)
    sweep = model.jump_angles(sweep_vals)
    ref = int(np.nonzero(sweep_vals == d_base)[0][0])
    ana = analyse_branches(params, sweep_vals, "subsidence", ref=ref, jumps=sweep)
    branches = ana.branches
    changes = [{"value": e.value, "count_below": e.count_below, "count_above": e.count_above} for e in ana.events]

    def case(d: float) -> SeriesCase:
        k = int(np.nonzero(sweep_vals == d)[0][0])  # 0, the base and the series are all in the sweep
        th, dr, s = sweep.angles(k), sweep.directions(k), sweep.sensitivity(k)
        letters = [_letter_of(branches, k, t) for t in th]
        f = QuasiStaticModel(params.updated(subsidence=d)).evaluate(theta)
        return SeriesCase(d, f, th, dr, s, letters)

    data = PaperData(params=params, theta=theta, base=case(d_base), reference=case(0.0),
                     series=[case(d) for d in series], sweep=sweep, branches=branches,
                     count_changes=changes, phases=gas_phases(params))
    log.debug("paper data: %d series, sweep of %d values, %d branches", len(series), sweep_vals.size,
              len(branches))
    return data


# ---------------------------------------------------------------------------- report
@dataclass
class PaperFigure:
    """One reproduced figure: output file, the paper's figure label, caption and drawing function."""

    file: str
    label: str
    caption: str
    draw: object  # () -> matplotlib Figure


def _jump_rows(case: SeriesCase) -> list[dict]:
    return [{"letter": lab, "direction": "up" if s > 0 else "down", "angle_deg": float(math.degrees(t)),
             "dtheta_dd_deg_per_mm": float(math.degrees(g) * 1e-3)}
            for t, s, g, lab in zip(case.theta_jump, case.direction, case.dtheta_dd, case.letters)]


def _fmt_jumps(case: SeriesCase) -> str:
    return ", ".join(f"{lab} = {math.degrees(t):.1f}° ({'up' if s > 0 else 'down'})"
                     for t, s, lab in zip(case.theta_jump, case.direction, case.letters)) or "none"


def paper_figures(data: PaperData) -> list[PaperFigure]:
    """The reproduced figures of the paper, in its order, with honest captions.

    Parameters
    ----------
    data
        From :func:`compute_paper_data`.

    Returns
    -------
    list of PaperFigure
        Drawing is deferred to each entry's ``draw()``.
    """
    p, th = data.params, data.theta
    base, ref, series = data.base, data.reference, data.series
    ds = [c.subsidence for c in series]
    d_list = ", ".join(f"{d * 1e3:g}" for d in ds) + " mm"
    d0 = f"d = {base.subsidence * 1e3:g} mm"
    figs: list[PaperFigure] = []

    # (panel, word, quantity = QuasiStaticForces attribute, unit, scale, unit and scale of the change)
    kin = (("a", "displacement", "x3", "mm", 1e3, "µm", 1e6),
           ("b", "velocity", "v3", "m/s", 1.0, "mm/s", 1e3),
           ("c", "acceleration", "a3", "m/s²", 1.0, "m/s²", 1.0))
    for sub, word, q, unit, sc, dunit, dsc in kin:
        ys = [getattr(c.forces, q) for c in series]
        y0 = getattr(ref.forces, q)
        dmax = max(float(np.max(np.abs(np.asarray(y) - y0))) for y in ys) * dsc if ys else 0.0
        figs.append(PaperFigure(
            f"fig2{sub}_{word}.png", f"Fig 2({sub})",
            f"Reconstruction of the paper's Fig 2({sub}): crosshead {word} {q} over crank angle for "
            f"d = {d_list} and for d = 0 (dashed), exact offset slider-crank kinematics (Eqs 1–7) at "
            f"{p['speed_rpm']:g} rpm. On this scale the curves nearly coincide; the lower panel shows the change "
            f"{q}(d) − {q}(0), at most {dmax:.3g} {dunit}, which grows in proportion to d.",
            lambda ys=ys, y0=y0, q=q, unit=unit, sc=sc, dunit=dunit, dsc=dsc, word=word, sub=sub:
            pp.plot_kinematic_series(th, ys, ds, y0, q, unit, sc, dunit, dsc,
                                     f"Fig 2({sub}) reconstruction: crosshead {word}")))

    ph_txt = "; ".join(f"{ph.name} {math.degrees(ph.start):.2f}° to {math.degrees(ph.end):.2f}°"
                       for ph in data.phases)
    figs.append(PaperFigure(
        "fig4_pressure.png", "Fig 4",
        f"Reconstruction of the paper's Fig 4: head-end cylinder pressure over crank angle ({d0}), the "
        f"four-phase polytropic cycle of Eq 11 with m = {p['polytropic_exponent']:g}, p_in = "
        f"{p['suction_pressure'] / 1e3:g} kPa, p_out = {p['discharge_pressure'] / 1e3:g} kPa and clearance "
        f"length S0 = {p['clearance_length'] * 1e3:g} mm. Phases (shaded): {ph_txt}. The phases change at "
        "the true dead centres, not exactly at 0° and 180° (see Model conventions)."
        + (" The crank-end pressure of the double-acting cylinder is dash-dotted." if p["double_acting"] else ""),
        lambda: pp.plot_gas_pressure(th, base.forces.p_he, data.phases, p["suction_pressure"],
                                     p["discharge_pressure"], base.forces.p_ce if p["double_acting"] else None,
                                     title=f"Fig 4 reconstruction: cylinder gas pressure, {d0}")))

    fv_max = [float(np.max(c.forces.F_v)) for c in series]
    fh_max, fv_base = float(np.max(base.forces.F_h)), float(np.max(np.abs(base.forces.F_v)))
    figs.append(PaperFigure(
        "fig5_rod_force.png", "Fig 5",
        f"Reconstruction of the paper's Fig 5: (a) the force of the bent piston rod on the crosshead, "
        f"F_v = 3dEI/L³ (Eqs 8–10), over crank angle for d = {d_list}; F_v is proportional to d and largest "
        f"at the head-end dead centre (0°), where the free rod length L = L0 + u is shortest "
        f"(L0 = {1e3 * (p['clearance_length'] if p['rod_length_model'] == 'paper' else p['rod_length_tdc']):g} mm); "
        f"peaks {', '.join(f'{v:.0f}' for v in fv_max)} N. (b) The gas force on the piston F_h = A (p − p_back) "
        f"for {d0} (peak {fh_max / 1e3:.1f} kN"
        + (f", {fh_max / fv_base:.0f} times the peak F_v at {d0}, but horizontal)." if fv_base > 0 else ")."),
        lambda: pp.plot_rod_and_gas_force(th, [c.forces.F_v for c in series], ds, base.forces.F_h,
                                          "Fig 5(a) reconstruction: rod force F_v = 3 d E I / L³",
                                          f"Fig 5(b): gas force on the piston, {d0}")))

    f = base.forces
    figs.append(PaperFigure(
        "fig6_conrod_force.png", "Fig 6",
        f"Reconstruction of the paper's Fig 6 ({d0}): (a) the conrod force F_r23 = (m3 a3 + F_h)/cos φ (Eq 12, "
        f"compression positive); (b) its vertical component F_r23 sin φ together with the rod force F_v. "
        f"Where the two cross, F_n = F_r23 sin φ − F_v changes sign: the jump points {_fmt_jumps(base)}. "
        "The paper's text calls the vertical component F_r23 cos φ; sin φ is the component consistent with "
        "its Eq 12 (see Model conventions).",
        lambda: pp.plot_conrod_force(th, f.F_r23, f.F_r23 * f.sin_phi, f.F_v, base.theta_jump, base.direction,
                                     base.letters, f"Fig 6(a) reconstruction: conrod force, {d0}",
                                     "Fig 6(b): vertical component of the conrod force vs the rod force")))

    figs.append(PaperFigure(
        "fig7_guide_force.png", "Fig 7",
        f"Reconstruction of the paper's Fig 7: the guide normal force F_n = F_r23 sin φ − F_v (Eq 13) over crank "
        f"angle for {d0}, with the jump points where it changes sign: {_fmt_jumps(base)}. F_n > 0: the crosshead "
        "bears on the lower guide; F_n < 0: on the upper guide. ▲ up-jump (lower to upper guide), "
        "▼ down-jump. Angles are roots of F_n refined to 1e-11 rad, not grid points.",
        lambda: pp.plot_guide_force_jumps(th, f.F_n, base.theta_jump, base.direction, base.letters,
                                          f"Fig 7 reconstruction: guide normal force and jump points, {d0}")))

    figs.append(PaperFigure(
        "fig8a_guide_force_series.png", "Fig 8(a)",
        f"Reconstruction of the paper's Fig 8, part (a): F_n over crank angle for d = {d_list} with each "
        "series' jump angles marked in its colour (numbers in the jump-angle table below); d = 0 dashed.",
        lambda: pp.plot_guide_force_series(th, [c.forces.F_n for c in series], ds,
                                           [(c.theta_jump, c.direction) for c in series],
                                           f"Fig 8(a) reconstruction: F_n for {len(ds)} subsidence values",
                                           f_n_ref=ref.forces.F_n)))

    vals = data.sweep.values
    change_txt = "; ".join(
        f"the number of jumps per revolution changes from {c['count_below']} to {c['count_above']} at "
        f"d ≈ {c['value'] * 1e3:.4g} mm" for c in data.count_changes) or \
        "the number of jumps per revolution does not change over the sweep"
    figs.append(PaperFigure(
        "fig8b_jump_angles_vs_d.png", "Fig 8(b)",
        f"Reconstruction of the paper's Fig 8, part (b): the jump angles as functions of the subsidence d over "
        f"{vals.min() * 1e3:g}–{vals.max() * 1e3:g} mm ({vals.size} values), each jump followed by continuity "
        f"and named as in Fig 7; the series are dotted. Over the sweep {change_txt} (there two jumps of "
        "opposite direction meet where F_n only touches zero, and dθ/dd grows without bound as that d is "
        "approached).",
        lambda: pp.plot_jump_branches(vals, data.branches, ds, data.count_changes,
                                      "Fig 8(b) reconstruction: jump angles vs subsidence")))

    lo, hi = ZOOM_WINDOW_DEG
    zoom = np.linspace(math.radians(lo), math.radians(hi), 2001)
    zf = [QuasiStaticModel(p.updated(subsidence=d)).evaluate(zoom).F_n for d in ds]
    zref = QuasiStaticModel(p.updated(subsidence=0.0)).evaluate(zoom).F_n
    near = [(c.subsidence, math.degrees(t), math.degrees(g) * 1e-3)
            for c in series for t, g in zip(c.theta_jump, c.dtheta_dd) if lo <= math.degrees(t) <= hi]
    near_txt = "; ".join(f"{t:.2f}° at d = {d * 1e3:g} mm (dθ/dd = {g:.2f} °/mm)" for d, t, g in near)
    figs.append(PaperFigure(
        "fig9_zoom_180.png", "Fig 9",
        f"Reconstruction of the paper's Fig 9: F_n near the crank-end dead centre, {lo:g}°–{hi:g}° "
        f"(2001 points), for d = {d_list} and d = 0 (dashed, crossing at 180°). The jump there: "
        f"{near_txt or 'none in this window'}.",
        lambda: pp.plot_guide_force_series(zoom, zf, ds, [(c.theta_jump, c.direction) for c in series],
                                           f"Fig 9 reconstruction: F_n near 180°", window_deg=ZOOM_WINDOW_DEG,
                                           f_n_ref=zref, annotate=True)))
    return figs


def _param_rows(params) -> list[dict]:
    rows = []
    for name, s in SPECS.items():
        v = params[name]
        if isinstance(v, bool):
            v = "true" if v else "false"
        rows.append({"name": name, "value": v, "unit": s.unit or "–", "description": s.description})
    return rows


def conventions(params) -> list[str]:
    """The model conventions that differ from a literal reading of the paper (one sentence each)."""
    p = params
    ratio = (p["rod_length_tdc"] / p["clearance_length"]) ** 3
    l0 = (f"L0 = rod_length_tdc = {p['rod_length_tdc'] * 1e3:g} mm" if p["rod_length_model"] == "tdc"
          else f"L0 = S0 = {p['clearance_length'] * 1e3:g} mm (the paper's literal Eq 10, rod_length_model = paper)")
    return [
        "Eq 13 is implemented as F_n = F_r23 sin φ − F_v. The paper's text (and its Figs 6–7) calls the vertical "
        "component of the conrod force \"F_r23 cos φ\"; with Eq 12, F_r23 = (m3 ẍ3 + F_h)/cos φ, cos φ is the "
        "horizontal direction cosine, so sin φ is the consistent vertical one.",
        f"Free rod length L = L0 + u with {l0}. Read literally, the paper's Eq 10 takes L0 = S0, the clearance "
        f"length ({p['clearance_length'] * 1e3:g} mm here), which would make F_v at the head-end dead centre "
        f"(rod_length_tdc/S0)³ ≈ {ratio:.3g} times larger than with L0 = rod_length_tdc; "
        "select it with --set rod_length_model=paper.",
        "The gas-cycle phases (Eq 11) start at the true dead centres θ_H = −asin(d/(l+r)) and "
        "θ_C = π − asin(d/(l−r)) of the offset mechanism instead of exactly 0 and π, and the piston travel u is "
        "measured from the true head-end dead centre; this keeps p continuous and changes Eq 11 by O(d²/(l S0)).",
        "Quasi-static: constant crank speed, rigid guides and a massless statically bent rod; there is no "
        "clearance dynamics (the crosshead 'jumps' instantly where F_n changes sign). Kinematics are exact "
        "(no small r/l or d/l expansions).",
        "Jump direction: up-jump where F_n goes from + to − as θ grows (the crosshead leaves the lower guide for "
        "the upper one), down-jump the reverse; dθ/dd is from the implicit-function theorem with CasADi AD.",
        "Numbers: the paper gives no numerical data, so all values come from the parameter set below "
        f"(\"{getattr(p, 'name', 'custom')}\"); the figures reproduce the paper's quantities and shapes, "
        "not its printed values.",
    ]


@dataclass
class PaperReport:
    """The rendered paper report, held in memory until :meth:`write`.

    Attributes
    ----------
    page
        The :class:`~xh_dae.reports.html.HtmlReport` (images embedded).
    images
        File name -> PNG bytes (the same images as embedded in the page).
    summary
        Every number the page shows (written as ``summary.json``).
    params_toml
        The resolved parameter set as TOML (``params.toml``).
    footer
        Last line of the page.
    """

    page: object
    images: dict
    summary: dict
    params_toml: str
    footer: str

    def write(self, out_dir) -> dict:
        """Write the PNGs, ``params.toml``, ``summary.json`` and, last, ``index.html`` into ``out_dir``.

        Every file is written atomically (:mod:`xh_dae.io`); nothing is rendered here, so a
        drawing failure can leave no partial output behind.

        Returns
        -------
        dict
            The summary, with ``output_dir`` set.
        """
        out = Path(out_dir)
        for name, png in self.images.items():
            with atomic_path(out / name) as tmp:
                tmp.write_bytes(png)
            log.debug("wrote %s", out / name)
        write_text(out / "params.toml", self.params_toml)
        summary = {**self.summary, "output_dir": str(out)}
        write_json(out / "summary.json", summary)
        self.page.write(out / "index.html", footer=self.footer)
        log.debug("wrote %s", out / "index.html")
        return summary


def build_paper_report(data: PaperData, dpi: float = 110, command: str | None = None) -> PaperReport:
    """Draw the figures and assemble the page, tables and summary in memory.

    Parameters
    ----------
    data
        From :func:`compute_paper_data`.
    dpi
        Resolution of the PNGs (the same images are embedded in the HTML).
    command
        The command line, recorded on the page and in the summary.

    Returns
    -------
    PaperReport
        Call :meth:`PaperReport.write` to write it.
    """
    p = data.params
    command = command or "xh-report paper"
    rep = HtmlReport("Crosshead subsidence: reconstruction of the paper's figures",
                     subtitle=f"xh-dae {__version__} · quasi-static model (paper Eqs 1–13) · parameter set "
                              f"\"{p.name}\" · d = {p['subsidence'] * 1e3:g} mm", dpi=dpi)
    rep.paragraph(
        "The figures below reconstruct the paper's Figs 2 and 4–9 from xh-dae's implementation of its "
        "quasi-static model of a crank–conrod–crosshead train whose crosshead has sunk by a subsidence d below "
        "its guide line. We do not have the paper's images: every figure is recomputed from the model with the "
        "parameter set listed here and is captioned as a reconstruction.")
    rep.heading("Model conventions", id="conventions")
    rep.bullets(conventions(p), cls="note")
    rep.heading("Parameters", id="parameters-section")
    desc = p.meta.get("description")
    rep.table(_param_rows(p), header=["name", "value", "unit", "description"], id="parameters",
              caption=f"Parameter set \"{p.name}\" (SI units)" + (f": {desc}" if desc else ""))
    rep.paragraph(f"Subsidence series: d = {', '.join(f'{c.subsidence * 1e3:g}' for c in data.series)} mm. "
                  f"Curves use {data.theta.size - 1} crank-angle points per revolution.")

    rep.heading("Figures", id="figures")
    images, figures = {}, []
    for pf in paper_figures(data):
        blk = rep.figure(pf.draw(), pf.caption, id=pf.file.removesuffix(".png"), label=pf.label,
                         alt=f"{pf.label}: " + pf.caption.split(": ", 1)[-1].split(". ")[0])
        images[pf.file] = blk.png
        figures.append({"file": pf.file, "label": pf.label, "caption": pf.caption, "bytes": len(blk.png)})

    rep.heading("Jump angles", id="jump-angles-section")
    cases = list(data.series) + ([] if any(c.subsidence == data.base.subsidence for c in data.series)
                                 else [data.base])
    rows = [{"d [mm]": c.subsidence * 1e3, "jump": r["letter"], "direction": r["direction"],
             "angle [deg]": r["angle_deg"], "dθ/dd [deg/mm]": r["dtheta_dd_deg_per_mm"]}
            for c in cases for r in _jump_rows(c)]
    rep.table(rows, header=["d [mm]", "jump", "direction", "angle [deg]", "dθ/dd [deg/mm]"], id="jump-angles",
              caption="Jump angles (sign changes of F_n) and their sensitivity to the subsidence, per d series",
              formats={"d [mm]": "{:g}", "angle [deg]": "{:.3f}", "dθ/dd [deg/mm]": "{:.3f}"})
    if data.count_changes:
        rep.table([{"d [mm]": c["value"] * 1e3, "jumps below": c["count_below"], "jumps above": c["count_above"]}
                   for c in data.count_changes], id="count-changes",
                  caption="Subsidence where the number of jumps per revolution changes (multisection on the root "
                          "count, then Newton on the fold condition F_n = ∂F_n/∂θ = 0)",
                  formats={"d [mm]": "{:.5f}"})

    rep.heading("Reproduce", id="reproduce")
    rep.paragraph(f"Command: {command}. The resolved parameter set is in params.toml next to this page "
                  "(use --params params.toml); every number shown is also in summary.json.")

    summary = {
        "report": "paper",
        "parameter_set": p.name,
        "parameters": p.to_dict(),
        "subsidence_series_m": [c.subsidence for c in data.series],
        "base": {"subsidence_m": data.base.subsidence, "jumps": _jump_rows(data.base)},
        "series": [{"subsidence_m": c.subsidence, "jumps": _jump_rows(c)} for c in data.series],
        "sweep": {"subsidence_min_m": float(data.sweep.values.min()),
                  "subsidence_max_m": float(data.sweep.values.max()), "n_values": int(data.sweep.values.size),
                  "branches": [{"letter": b.letter, "direction": "up" if b.direction > 0 else "down",
                                "subsidence_from_m": float(data.sweep.values[b.k[0]]),
                                "subsidence_to_m": float(data.sweep.values[b.k[-1]])} for b in data.branches]},
        "jump_count_changes": [{"subsidence_m": c["value"], "count_below": c["count_below"],
                                "count_above": c["count_above"]} for c in data.count_changes],
        "gas_phases_deg": [{"phase": ph.name, "start": math.degrees(ph.start), "end": math.degrees(ph.end)}
                           for ph in data.phases],
        "figures": figures,
        "conventions": conventions(p),
        "index": "index.html",
        "dpi": dpi,
        "xh_dae_version": __version__,
        "command": command,
    }
    return PaperReport(rep, images, summary, to_toml(p), f"xh-dae {__version__} · {command}")
