"""The monitoring report of a record (``xh-report monitor``): renders a :class:`~xh_dae.analysis.monitor.MonitorData`.

Output folder:

* ``index.html`` — self-contained (figures embedded), written last;
* ``overview.png``, ``impact_zooms.png``, ``segments.png`` — the same figures as files, at the
  report's resolution (open them to zoom further);
* ``segments.csv`` — the 36 × 10° table (:mod:`~xh_dae.analysis.segments`), per revolution and
  ``all``; with limits, ``limit`` and ``exceeded`` columns per channel;
* ``impacts.csv`` — the impacts detected in the signal, with the nearest model impact;
* ``model_events.csv`` — quasi-static jumps, DAE lift-offs and impacts;
* ``revolution_mean.csv`` — the mean revolution of every channel, the pressure and the rod load
  on the crank-angle grid;
* ``summary.json`` (every number shown) and ``params.toml`` (the model's parameter set).

The page and files are assembled in memory (:func:`build_monitor_report`) and written by
:meth:`MonitorReport.write` — the writer of the paper report, with the tables added.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import columns as C
from .._version import __version__
from ..io import write_csv
from ..parameters import to_toml
from ..plotting.monitor import plot_impact_zooms, plot_overview, plot_segments
from .html import DEFAULT_CSS, HtmlReport
from .paper import PaperReport

log = logging.getLogger(__name__)

#: the report's style sheet: the default one with room for wide crank-angle figures
WIDE_CSS_EXTRA = "\nbody { max-width: 1500px; }\ntable { font-size: .88em; }\n"


@dataclass
class MonitorReport(PaperReport):
    """The rendered monitor report (module doc); ``tables``: CSV file name -> DataFrame."""

    tables: dict = field(default_factory=dict)

    def write(self, out_dir) -> dict:
        """Write the CSV tables, then the paper report's files (PNGs, params.toml, summary.json, index.html)."""
        for name, df in self.tables.items():
            write_csv(Path(out_dir) / name, df)
        return super().write(out_dir)


def impacts_frame(data) -> pd.DataFrame:
    """The detected impacts as ``impacts.csv`` (units in the headers)."""
    d = data.detected
    return pd.DataFrame({
        "revolution": d.revolution.astype(int),
        "time [s]": d.time_s,
        "onset angle [deg]": d.angle_deg,
        f"peak |{C.name_of(d.channel)}| [m/s^2]": d.peak,
        "peak angle [deg]": d.peak_angle_deg,
        "nearest model impact [deg]": data.nearest_deg,
        "detected - model [deg]": data.difference_deg,
    })


def events_frame(data) -> pd.DataFrame:
    """Model angles as ``model_events.csv``: kind, angle, guide or direction."""
    ev = data.events
    rows = [("quasi-static jump", a, d) for a, d in zip(ev.jump_angles_deg, ev.jump_directions)]
    rows += [("DAE lift-off", a, "") for a in ev.liftoff_angles_deg]
    landing = {round(a, 9): g for a, g in zip(ev.impact_angles_deg, ev.impact_on)}
    rows += [("DAE impact", a, f"on the {landing[round(a, 9)]} guide (jump)" if round(a, 9) in landing else "bounce")
             for a in ev.all_impact_angles_deg]
    return pd.DataFrame(rows, columns=["event", "angle [deg]", "note"])


def mean_frame(data) -> pd.DataFrame:
    """The mean revolution on the grid as ``revolution_mean.csv``."""
    cols = {C.CRANK_ANGLE: data.grid_deg}
    for k, v in data.mean.items():
        cols[f"mean {k}"] = v
    for k, v in data.pressure.items():
        cols[f"{k} [Pa]"] = v
    cols[C.F_X] = data.rod_load
    return pd.DataFrame(cols)


def _estimate_rows(fit) -> list[dict]:
    rows = []
    for name, e in fit.estimates.items():
        ci = e.get("ci95") or [None, None]
        rows.append({"parameter": name, "kind": e.get("kind", ""), "estimate": e.get("value"),
                     "std. error": e.get("stderr"), "95 % low": ci[0], "95 % high": ci[1], "unit": e.get("unit", "")})
    for name, d in fit.derived.items():
        ci = d.get("ci95") or [None, None]
        rows.append({"parameter": name, "kind": "derived" + (f" ({d['note']})" if d.get("note") else ""),
                     "estimate": d.get("value"), "std. error": d.get("stderr"), "95 % low": ci[0],
                     "95 % high": ci[1], "unit": d.get("unit", "")})
    return rows


def _bullets(data) -> list[str]:
    d, ev, rv = data.detected, data.events, data.reversal
    out = [f"Record {data.source}: {data.angles.revolutions} complete revolutions, channels "
           f"{', '.join(data.channels)}; crank angle from {data.angles.source}.",
           f"Model: parameter set \"{data.params.name}\", d = {data.params['subsidence'] * 1e3:.4g} mm, "
           f"{data.params['speed_rpm']:g} rpm"
           + (f"; parameters of the fit {data.fit.path}" if data.fit is not None else "; no fit given (--fit)") + ".",
           f"Cylinder pressure: {data.pressure_source}.",
           f"Quasi-static jumps at {_angles(ev.jump_angles_deg)}; DAE lift-offs at {_angles(ev.liftoff_angles_deg)}; "
           f"DAE impacts (contact starts) at {_angles(ev.all_impact_angles_deg)}.",
           f"Detected in {d.channel}: {len(d)} impacts over {data.angles.revolutions} revolutions "
           f"(threshold {d.threshold:.3g} m/s², noise σ {d.sigma:.3g} m/s²)"
           + (f"; largest |detected − model| {np.nanmax(np.abs(data.difference_deg)):.2f}°" if len(d) else "") + ".",
           f"API 618 rod-load reversal: {rv.reversal_deg:.1f}° of crank angle, peak reverse load "
           f"{rv.peak_reverse_percent:.1f} % of the peak load — "
           + ("meets" if rv.meets_api618 else "does NOT meet") + " the minimums (15°, 3 %).",
           ]
    if data.limits:
        n_exc = _exceedance_count(data)
        out.append(f"Segment limits: {n_exc} segment(s) over their limit (per revolution and overall rows).")
    return out


def _angles(a) -> str:
    return ", ".join(f"{x:.1f}°" for x in a) or "none"


def _exceedance_count(data) -> int:
    return int(sum(data.segments[c].sum() for c in data.segments.columns if str(c).endswith("exceeded")))


def build_monitor_report(data, dpi: float = 150, command: str | None = None) -> MonitorReport:
    """Draw the figures and assemble the page, tables and summary in memory (module doc).

    Parameters
    ----------
    data
        From :func:`~xh_dae.analysis.monitor.compute_monitor`.
    dpi
        Resolution of the PNGs (the same images are embedded in the HTML).
    command
        The command line, recorded on the page and in the summary.
    """
    command = command or "xh-report monitor"
    rep = HtmlReport(f"Monitoring view: {Path(data.source).name}",
                     subtitle=f"xh-dae {__version__} · crosshead acceleration against crank angle · "
                              f"{data.angles.revolutions} revolutions", css=DEFAULT_CSS + WIDE_CSS_EXTRA, dpi=dpi)
    rep.heading("Summary", id="summary")
    for w in data.warnings:
        rep.paragraph("Warning: " + w, cls="note")
    rep.bullets(_bullets(data))
    images, figures = {}, []

    def fig(name, f, caption):
        blk = rep.figure(f, caption + f" Full resolution: {name} next to this page.", id=name.removesuffix(".png"))
        images[name] = blk.png
        figures.append({"file": name, "caption": caption, "bytes": len(blk.png)})

    rep.heading("Acceleration, pressure and rod load", id="overview-section")
    fig("overview.png", plot_overview(data),
        "Measured acceleration against crank angle: every revolution (grey; with more than 40 revolutions, 40 of "
        "them over a light band from the smallest to the largest value of all), their mean (black) and the DAE model "
        "(orange); below, the cylinder pressure and the combined rod load F_x on the same axis. Purple dashed: "
        "quasi-static jump angles (sign changes of F_n, letters A, B, ...); green dotted: the DAE's lift-offs; red: "
        "the DAE's impacts (contact starts); blue triangles: impact onsets detected in the signal; red bands: "
        "segments over their limit; brown dots: the rod-load reversals.")
    fig("impact_zooms.png", plot_impact_zooms(data),
        f"Zoom of ±8° around each model impact ({data.detected.channel}): each measured pulse's onset (blue "
        "triangle) against the model's impact angle (red line).")

    rep.heading("Impacts", id="impacts")
    rep.paragraph(
        "Detection: the deviation from a 20° moving median is rectified and spread by a 1° moving maximum (the "
        "envelope); each run above the threshold (default: the larger of 10 noise sigmas and 5 % of the largest "
        "pulse; runs closer than 3° merged) is one impact. Its angle is the pulse's onset: where |a − b| first "
        "exceeds the larger of 4 sigmas and 5 % of the pulse, b a straight line fitted to the 3° of signal "
        "ending 1° before the pulse's half-height point. The model's impact angles are contact starts, so the "
        "two are comparable; the difference is to the nearest DAE impact on the circle.")
    imp = impacts_frame(data)
    rep.table(imp, id="detected-impacts",
              caption=f"Impacts detected in {data.detected.channel} (envelope above {data.detected.threshold:.3g} m/s²; "
                      "angle = onset of the pulse) and the nearest DAE impact",
              formats={"time [s]": "{:.5f}", "onset angle [deg]": "{:.2f}", "peak angle [deg]": "{:.2f}",
                       imp.columns[3]: "{:.1f}", "nearest model impact [deg]": "{:.2f}",
                       "detected - model [deg]": "{:+.2f}"})
    ev = events_frame(data)
    rep.table(ev, id="model-events", caption="Model angles: quasi-static jumps (direction), DAE lift-offs and impacts",
              formats={"angle [deg]": "{:.2f}"})

    rep.heading("Rod load (API 618)", id="rod-load")
    rv = data.reversal
    rep.table([{"compression [deg]": rv.compression_deg, "tension [deg]": rv.tension_deg,
                "reversal [deg]": rv.reversal_deg, "peak compression [kN]": rv.peak_compression_N / 1e3,
                "peak tension [kN]": rv.peak_tension_N / 1e3, "reverse load [%]": rv.peak_reverse_percent,
                "reversal angles [deg]": ", ".join(f"{a:.1f}" for a in rv.reversal_angles_deg),
                "meets API 618": "yes" if rv.meets_api618 else "no"}],
              caption="Combined rod load reversal (API 618 §6.6: at least 15° and 3 %), from the quasi-static "
                      f"F_x with the {data.pressure_source.split(' (')[0]} pressure",
              formats={k: "{:.1f}" for k in ("compression [deg]", "tension [deg]", "reversal [deg]",
                                              "peak compression [kN]", "peak tension [kN]", "reverse load [%]")})
    if data.fit is not None:
        rep.heading("Fit", id="fit")
        f = data.fit
        rep.paragraph(f"Estimates of {f.path} ({'converged' if f.converged else 'NOT converged'}, exit code "
                      f"{f.exit_code}); the model above uses them.")
        rep.table(_estimate_rows(f), id="estimates", caption="Fit estimates with 95 % intervals (SI units)",
                  formats={k: "{:.6g}" for k in ("estimate", "std. error", "95 % low", "95 % high")})

    rep.heading("Segments", id="segments")
    fig("segments.png", plot_segments(data),
        "Peak |a| (bars) and RMS (dots) per 10° crank-angle segment over all revolutions"
        + (", limits (dashed) and segments over them (red)" if data.limits else "")
        + ("; below, the peak per revolution and segment" if data.angles.revolutions > 1 else "") + ".")
    overall = data.segments[data.segments["revolution"] == "all"]
    seg_formats = {c: "{:.3g}" for c in data.segments.columns if "[m/s^2]" in str(c)}
    seg_formats.update({c: (lambda v: "EXCEEDED" if v else "") for c in data.segments.columns
                        if str(c).endswith("exceeded")})
    rep.table(overall, id="segment-table",
              caption="36 × 10° segments over all revolutions (segment k covers [10k, 10k + 10)°); per-revolution "
                      "rows are in segments.csv", formats=seg_formats)
    if data.limits:
        exc = [c for c in data.segments.columns if str(c).endswith("exceeded")]
        mask = data.segments[exc].any(axis=1)
        rep.table(data.segments[mask], id="exceedances",
                  caption=f"Segments over their limit ({int(mask.sum())} rows)", formats=seg_formats)

    rep.heading("Files and reproduction", id="files")
    tables = {"segments.csv": data.segments, "impacts.csv": imp, "model_events.csv": ev,
              "revolution_mean.csv": mean_frame(data)}
    rep.bullets([f"{n}: {d}" for n, d in (
        ("segments.csv", "peak and RMS per revolution and segment, and overall (revolution 'all')"),
        ("impacts.csv", "detected impacts and the nearest model impact"),
        ("model_events.csv", "quasi-static jumps, DAE lift-offs and impacts"),
        ("revolution_mean.csv", "mean revolution of every channel, pressure and rod load"),
        ("overview.png, impact_zooms.png, segments.png", "the figures at full resolution"),
        ("summary.json, params.toml", "every number shown; the model's parameter set"))])
    rep.paragraph(f"Command: {command}")

    d = data.detected
    summary = {
        "report": "monitor",
        "record": data.source,
        "dataset": data.dataset_info,
        "revolutions": data.angles.revolutions,
        "crank_angle_source": data.angles.source,
        "channels": list(data.channels),
        "parameter_set": data.params.name,
        "parameters": data.params.to_dict(),
        "fit": None if data.fit is None else {"file": str(data.fit.path), "converged": data.fit.converged,
                                              "estimates": data.fit.estimates, "derived": data.fit.derived},
        "pressure_source": data.pressure_source,
        "warnings": data.warnings,
        "quasi_static_jump_angles_deg": data.events.jump_angles_deg,
        "dae": {"liftoff_angles_deg": data.events.liftoff_angles_deg,
                "impact_angles_deg": data.events.impact_angles_deg,
                "all_impact_angles_deg": data.events.all_impact_angles_deg, "impact_on": data.events.impact_on},
        "detected_impacts": {"channel": d.channel, "threshold_m_s2": d.threshold, "noise_sigma_m_s2": d.sigma,
                             "count": len(d), "rows": imp.to_dict(orient="records"),
                             "max_abs_difference_deg": float(np.nanmax(np.abs(data.difference_deg)))
                             if len(d) else None},
        "rod_load_reversal": data.reversal.to_dict(),
        "segment_limits": bool(data.limits),
        "exceedances": _exceedance_count(data) if data.limits else 0,
        "figures": figures,
        "tables": list(tables),
        "index": "index.html",
        "dpi": dpi,
        "xh_dae_version": __version__,
        "command": command,
    }
    card = data.params.get("pressure_card")
    return MonitorReport(rep, images, summary, to_toml(data.params, card_path=None if card is None
                                                                 else card.source),
                         f"xh-dae {__version__} · {command}", tables)

