"""``xh-report trend``: the subsidence of many fitted records against time, its trend and forecast.

:func:`compute_trend` turns the points read by :mod:`xh_dae.estimation.series` into one
:class:`SeriesResult` per series: the fits it uses (status ``ok`` with an estimate and a time),
the robust weighted linear trend of :mod:`xh_dae.analysis.trend` (3 or more fits) and a
:class:`~xh_dae.analysis.trend.Forecast` per level. :func:`build_trend_report` renders it (nothing
written); :meth:`TrendReport.write` writes

* ``trend.csv`` — one row per fit: series, timestamp, file, status, whether the trend uses it,
  d with its 95 % interval and the standard error derived from it, the robust weight, the
  standardized residual, the outlier flag and the trend line with its 95 % band at that time;
* ``forecast.csv`` — one row per series and level: status, the crossing date and its 95 %
  interval (the band crossing), slope, variance factor;
* ``trend.png`` (:func:`~xh_dae.plotting.trend.plot_trend`), ``summary.json`` and, last,
  ``index.html`` (self-contained, :class:`~xh_dae.reports.html.HtmlReport`).

A danger level is *exceeded* when the latest fit a series uses has d at or above it; the CLI
then exits 1 (for scripts and cron).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .._version import __version__
from ..analysis.trend import Forecast, TrendFit, fit_trend, forecast, sigma_from_ci95
from ..io import atomic_path, to_json, write_csv, write_json
from ..plotting.trend import plot_trend
from ..timestamps import format_date, format_timestamp
from .html import HtmlReport, figure_to_png

log = logging.getLogger(__name__)

DAY = 86400.0
YEAR = 365.25 * DAY
#: default forecast horizon after the latest record [s]
DEFAULT_HORIZON = 365.0 * DAY
LEVEL_NAMES = ("alarm", "danger")


@dataclass
class SeriesResult:
    """One series: its points (sorted by time), which the trend uses, the trend and forecasts."""

    name: str
    points: list
    used: np.ndarray
    trend: TrendFit | None
    note: str
    forecasts: list = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"series {self.name}" if self.name else "all records"

    @property
    def latest(self):
        idx = np.flatnonzero(self.used)
        return self.points[idx[-1]] if idx.size else None


@dataclass
class TrendData:
    """Everything the report shows (module doc)."""

    series: list
    levels: dict
    level_sources: dict
    horizon: float
    inputs: list
    timestamp_from: str
    group_by: str
    robust: bool = True

    @property
    def danger_exceeded(self) -> list[str]:
        """Labels of the series whose latest used fit is at or above the danger level."""
        return [s.label for s in self.series for f in s.forecasts if f.level_name == "danger"
                and f.status == "exceeded"]


def compute_trend(points: Sequence, levels: dict, level_sources: dict, horizon: float = DEFAULT_HORIZON,
                  robust: bool = True, inputs=(), timestamp_from: str = "auto", group_by: str = "none") -> TrendData:
    """Group, fit and forecast (module doc). ``points`` have their time and group set."""
    groups: dict[str, list] = {}
    for p in points:
        groups.setdefault(p.group, []).append(p)
    out = []
    for name in sorted(groups):
        pts = sorted(groups[name], key=lambda p: (math.isnan(p.time), p.time))
        used = np.array([p.status == "ok" and p.has_estimate and math.isfinite(p.time) for p in pts])
        trend, note = None, ""
        k = np.flatnonzero(used)
        if k.size < 3:
            note = f"{k.size} usable fit(s): a trend needs at least 3"
        elif np.ptp([pts[i].time for i in k]) <= 0:
            note = "every usable fit has the same time: no trend in time"
        else:
            t = np.array([pts[i].time for i in k])
            v = np.array([pts[i].value for i in k])
            sig = sigma_from_ci95([pts[i].lo for i in k], [pts[i].hi for i in k])
            trend = fit_trend(t, v, sig, robust=robust)
        s = SeriesResult(name, pts, used, trend, note)
        last = s.latest
        if last is not None:
            s.forecasts = [forecast(trend, ln, levels[ln], last.time, last.value, horizon)
                           for ln in LEVEL_NAMES if levels.get(ln) is not None]
        out.append(s)
    return TrendData(out, dict(levels), dict(level_sources), float(horizon), [str(i) for i in inputs],
                     timestamp_from, group_by, robust)


# ============================================================================ texts
def _date(t: float) -> str:
    return format_date(t)


def forecast_text(f: Forecast, latest_value: float) -> tuple[str, str]:
    """(what the series says about the level, its 95 % interval) in words, dates in UTC."""
    c = f.crossing
    if f.status == "exceeded":
        main = f"exceeded (latest estimate {latest_value * 1e3:.3f} mm)"
        if c is not None and math.isfinite(c.time):
            main += f"; the trend line crossed it on {_date(c.time)}"
    elif f.status == "no trend":
        main = "no trend (fewer than 3 usable fits)"
    elif f.status == "not reached within the horizon":
        main = (f"not reached within the horizon (to {_date(f.horizon_end)})"
                + ("; the trend does not rise" if not math.isfinite(c.time) else f"; the line reaches it {_date(c.time)}"))
    elif f.status == "reached by the trend":
        main = f"the trend line crossed it on {_date(c.time)} (latest estimate below)"
    else:
        main = _date(c.time)
    if c is None or not math.isfinite(c.time):
        return main, "–"
    if not (math.isfinite(c.lo) or math.isfinite(c.hi)):
        return main, "not bounded (the slope is not significantly above zero)"
    lo = _date(c.lo) if math.isfinite(c.lo) else "open"
    if not math.isfinite(c.hi):
        hi = "no upper bound"
    elif c.hi > f.horizon_end:
        hi = f"after the horizon ({_date(c.hi)})"
    else:
        hi = _date(c.hi)
    return main, f"{lo} – {hi}"


# ============================================================================ tables
def points_table(data: TrendData):
    """The ``trend.csv`` table (module doc)."""
    recs = []
    for s in data.series:
        k = 0
        for p, u in zip(s.points, s.used):
            rec = {"series": s.name, "timestamp [UTC]": format_timestamp(p.time), "file": p.data_file,
                   "status": p.status, "used": bool(u), "subsidence [m]": p.value,
                   "subsidence ci95 lo [m]": p.lo, "subsidence ci95 hi [m]": p.hi,
                   "subsidence stderr [m]": float(sigma_from_ci95(p.lo, p.hi)) if p.has_estimate else math.nan,
                   "robust weight [-]": math.nan, "standardized residual [-]": math.nan, "outlier": False,
                   "trend [m]": math.nan, "trend ci95 lo [m]": math.nan, "trend ci95 hi [m]": math.nan}
            tr = s.trend
            if tr is not None and u:
                rec["robust weight [-]"] = float(tr.robust_weights[k])
                rec["standardized residual [-]"] = float(tr.standardized[k])
                rec["outlier"] = bool(tr.outliers[k])
            if tr is not None and u:
                k += 1
            if tr is not None and math.isfinite(p.time):
                lo, hi = tr.band(p.time)
                rec.update({"trend [m]": float(tr.value(p.time)), "trend ci95 lo [m]": float(lo),
                            "trend ci95 hi [m]": float(hi)})
            recs.append(rec)
    return pd.DataFrame(recs)


def forecast_rows(data: TrendData) -> list[dict]:
    """One row per series and level (``forecast.csv``, ``summary.json["forecasts"]``)."""
    rows = []
    for s in data.series:
        last = s.latest
        tr = s.trend
        for f in s.forecasts:
            main, interval = forecast_text(f, last.value)
            c = f.crossing
            rows.append({
                "series": s.name, "level": f.level_name, "level_m": f.level, "status": f.status, "text": main,
                "interval_text": interval,
                "crossing": format_timestamp(c.time) if c is not None else "",
                "crossing_lo": format_timestamp(c.lo) if c is not None and math.isfinite(c.lo) else "",
                "crossing_hi": format_timestamp(c.hi) if c is not None and math.isfinite(c.hi) else "",
                "bounded": bool(c.bounded) if c is not None else False,
                "latest": format_timestamp(last.time), "latest_m": last.value,
                "horizon_end": format_timestamp(f.horizon_end),
                "slope_m_per_s": tr.slope if tr is not None else math.nan,
                "slope_stderr_m_per_s": tr.slope_stderr if tr is not None else math.nan,
                "variance_factor": tr.phi if tr is not None else math.nan})
    return rows


def _forecast_table(rows: list[dict]):
    return pd.DataFrame([{
        "series": r["series"], "level": r["level"], "level [m]": r["level_m"], "status": r["status"],
        "crossing [UTC]": r["crossing"], "crossing ci95 lo [UTC]": r["crossing_lo"],
        "crossing ci95 hi [UTC]": r["crossing_hi"], "latest [UTC]": r["latest"], "latest subsidence [m]": r["latest_m"],
        "horizon end [UTC]": r["horizon_end"], "slope [m/s]": r["slope_m_per_s"],
        "slope stderr [m/s]": r["slope_stderr_m_per_s"], "variance factor [-]": r["variance_factor"],
        "forecast": r["text"], "interval": r["interval_text"]} for r in rows],
        columns=["series", "level", "level [m]", "status", "crossing [UTC]", "crossing ci95 lo [UTC]",
                 "crossing ci95 hi [UTC]", "latest [UTC]", "latest subsidence [m]", "horizon end [UTC]",
                 "slope [m/s]", "slope stderr [m/s]", "variance factor [-]", "forecast", "interval"])


# ============================================================================ report
@dataclass
class TrendReport:
    """The rendered trend report, held in memory until :meth:`write` (module doc)."""

    page: object
    images: dict
    tables: dict
    summary: dict
    footer: str

    def write(self, out_dir, protect=()) -> dict:
        """Write the PNG, CSVs, ``summary.json`` and, last, ``index.html`` (all atomic); every file
        is read back (the CSVs by pandas, the JSON by ``json``) before the page is written."""
        out = Path(out_dir)
        protect = tuple(Path(p) for p in protect)
        for name, png in self.images.items():
            with atomic_path(out / name, protect) as tmp:
                tmp.write_bytes(png)
        for name, df in self.tables.items():
            write_csv(out / name, df, protect, float_format="%.12g")
            back = pd.read_csv(out / name, keep_default_na=False)
            if list(back.columns) != list(df.columns) or len(back) != len(df):
                raise OSError(f"{out / name} did not read back as written")
        summary = {**self.summary, "output_dir": str(out)}
        write_json(out / "summary.json", summary, protect)
        json.loads((out / "summary.json").read_text(encoding="utf-8"))
        for name, png in self.images.items():
            if (out / name).read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
                raise OSError(f"{out / name} is not a PNG file")
        self.page.write(out / "index.html", footer=self.footer, protect=protect)
        return summary


def _mm(v: float) -> str:
    return f"{v * 1e3:.3f}" if math.isfinite(v) else "–"


def build_trend_report(data: TrendData, dpi: float = 120, command: str | None = None) -> TrendReport:
    """Draw the figure and assemble page, tables and summary in memory (nothing is written)."""
    command = command or "xh-report trend"
    n_fits = sum(len(s.points) for s in data.series)
    n_used = sum(int(s.used.sum()) for s in data.series)
    horizon_days = data.horizon / DAY
    lv = {k: v for k, v in data.levels.items() if v is not None}
    rep = HtmlReport("Subsidence trend and forecast",
                     subtitle=f"xh-dae {__version__} · {n_fits} fits in {len(data.series)} series · "
                              f"levels: " + (", ".join(f"{k} {v * 1e3:g} mm ({data.level_sources[k]})"
                                                       for k, v in lv.items()) or "none")
                              + f" · horizon {horizon_days:g} days", dpi=dpi)
    rep.paragraph("The crosshead subsidence d fitted from each record (xh-fit), with its 95 % interval, against the "
                  "time of the record; a robust weighted linear trend through the fits, and the date the trend "
                  "reaches each level with a 95 % interval. Dates are UTC.")
    # -------------------------------------------------------------- summary
    rep.heading("Summary", id="summary")
    frows = forecast_rows(data)
    items = []
    for s in data.series:
        last = s.latest
        who = f"{s.label}: " if len(data.series) > 1 else ""
        if last is None:
            items.append(f"{who}no usable fit (status ok with an estimate and a time).")
            continue
        above = [f.level_name for f in s.forecasts if f.status == "exceeded"]
        state = ("at or above the " + " and ".join(above) + " level") if above else "below every level"
        items.append(f"{who}latest d = {_mm(last.value)} mm on {_date(last.time)}, {state}.")
        if s.trend is not None:
            tr = s.trend
            txt = (f"{who}trend {tr.slope * YEAR * 1e3:+.3f} ± {tr.quantile * tr.slope_stderr * YEAR * 1e3:.3f} "
                   f"mm/year (95 %) from {int(s.used.sum())} fits")
            n_out = int(tr.outliers.sum())
            used_pts = [p for p, u in zip(s.points, s.used) if u]
            when = ", ".join(_date(p.time) for p, o in zip(used_pts, tr.outliers) if o)
            txt += f", {n_out} outlier(s) down-weighted ({when})." if n_out else "."
            if tr.between > 0:
                txt += (f" The fits scatter about the line by {tr.between * 1e6:.3g} µm beyond their own intervals "
                        "(between-record scatter s_b, added to every fit's variance).")
        else:
            txt = f"{who}no trend: {s.note}."
        items.append(txt)
        for r in (r for r in frows if r["series"] == s.name):
            txt = f"{who}{r['level']} level ({r['level_m'] * 1e3:g} mm): {r['text']}"
            items.append(txt + (f" (95 %: {r['interval_text']})." if r["interval_text"] != "–" else "."))
    rep.bullets(items)
    if data.danger_exceeded:
        rep.paragraph("DANGER: the latest fit of " + ", ".join(data.danger_exceeded) + " is at or above the danger "
                      "level (xh-report trend exits with code 1).", cls="note")
    if not lv:
        rep.paragraph("No alarm or danger level is set (give --alarm/--danger, or subsidence_alarm/"
                      "subsidence_danger in the parameter set): no forecast.", cls="note")
    # -------------------------------------------------------------- figure
    rep.heading("Subsidence against time", id="trend")
    fig = plot_trend(data.series, lv, title=None)
    png = figure_to_png(fig, dpi)
    half = max((p.hi - p.lo) / 2 for s in data.series for p in s.points if p.has_estimate)
    span = max(p.value for s in data.series for p in s.points if p.has_estimate)
    small = (f" The fits' 95 % intervals (±{half * 1e3:.3g} mm at most) are mostly smaller than the markers; "
             "the table below lists them." if half < 0.02 * max(span, max(lv.values(), default=0.0)) else "")
    rep.figure(png, "The fitted subsidence d of each record with its 95 % interval (filled circles: fits the trend "
                    "uses at full weight; hollow circles: down-weighted by the robust fit; red squares: outliers, "
                    "|standardized residual| > 3; grey diamonds: fits not used). Blue line and band: the weighted "
                    "linear trend and its 95 % confidence band, drawn to the end of the forecast horizon; the dotted "
                    "vertical line is the latest record. Dashed lines: the alarm (orange) and danger (red) levels; "
                    "a triangle marks the date the trend reaches a level and the bar on the level its 95 % interval "
                    "(cut at the horizon)." + small, id="figure-trend", alt="subsidence against time with trend and levels")
    # -------------------------------------------------------------- forecast table
    rep.heading("Forecast", id="forecast")
    rep.table([{"series": r["series"] or "all", "level": r["level"], "level [mm]": r["level_m"] * 1e3,
                "latest d [mm]": r["latest_m"] * 1e3, "status": r["status"], "date reached": r["text"],
                "95 % interval": r["interval_text"].replace("-", "\u2011")} for r in frows] or [{"forecast": "no level set"}],
              formats={"level [mm]": "{:.3f}", "latest d [mm]": "{:.3f}"})
    rows = []
    for s in data.series:
        tr = s.trend
        rows.append({"series": s.name or "all", "fits": len(s.points), "used": int(s.used.sum()),
                     "slope [mm/year]": tr.slope * YEAR * 1e3 if tr else None,
                     "slope 95 % ± [mm/year]": tr.quantile * tr.slope_stderr * YEAR * 1e3 if tr else None,
                     "d at latest, trend [mm]": float(tr.value(s.latest.time)) * 1e3 if tr else None,
                     "variance factor φ": tr.phi if tr else None,
                     "between-record scatter s_b [µm]": tr.between * 1e6 if tr else None,
                     "outliers": int(tr.outliers.sum()) if tr else None, "note": s.note})
    rep.table(rows, caption="Trend per series", formats={"slope [mm/year]": "{:+.4f}", "slope 95 % ± [mm/year]": "{:.4f}",
                                                        "d at latest, trend [mm]": "{:.4f}", "variance factor φ": "{:.3g}",
                                                        "between-record scatter s_b [µm]": "{:.3g}"})
    # -------------------------------------------------------------- points
    rep.heading("Fits", id="fits")
    rep.paragraph("Every fit read, in time order per series (file names without their folders; trend.csv has the "
                  "full paths). z is the standardized residual of the robust trend fit.")
    table = points_table(data)
    def unbroken(text: str) -> str:  # no line breaks inside a date or a file name (non-breaking hyphen, space)
        return text.replace("-", "\u2011").replace(" ", "\u00a0")

    fit_rows = []
    for r in table.to_dict("records"):
        row = {"series": r["series"] or "all"} if len(data.series) > 1 else {}
        row.update({"time [UTC]": unbroken(r["timestamp [UTC]"][:16].replace("T", " ")),
                    "file": unbroken(r["file"].replace("\\", "/").rsplit("/", 1)[-1]),
                    "status": r["status"], "used": "yes" if r["used"] else "no",
                    "d [mm]": r["subsidence [m]"] * 1e3, "95 % lo [mm]": r["subsidence ci95 lo [m]"] * 1e3,
                    "95 % hi [mm]": r["subsidence ci95 hi [m]"] * 1e3, "robust weight": r["robust weight [-]"],
                    "z": r["standardized residual [-]"], "outlier": "yes" if r["outlier"] else ""})
        fit_rows.append(row)
    rep.table(fit_rows, formats={"d [mm]": "{:.4f}", "95 % lo [mm]": "{:.4f}", "95 % hi [mm]": "{:.4f}",
                                 "robust weight": "{:.3f}", "z": "{:+.2f}"})
    # -------------------------------------------------------------- method
    rep.heading("Method", id="method")
    rep.bullets([
        "Model: d_i = a + b (t_i − t_0) + e_i, linear in time, with e_i normal of variance φ (σ_i² + s_b²); σ_i is "
        "the fit's standard error taken from its 95 % interval, σ_i = (hi − lo)/(2·1.96); s_b a between-record "
        "scatter common to all records (the wear's wander from the line and the fits' model error, which their "
        "intervals do not hold); φ ≥ 1 a variance factor that may widen the intervals, never narrow them.",
        "Weights w_i = 1/(σ_i² + s_b²). s_b is the smallest value ≥ 0 for which the standardized residuals "
        "z_i = r_i √w_i have 1.4826 · median |z_i| ≤ 1 (a robust scale: outliers do not inflate it). Robust to "
        "outliers by Huber IRLS: weights h_i = min(1, 1.345/|z_i|), iterated with s_b; fits with |z_i| > 3 are "
        "flagged as outliers. φ = max(1, Σ w_i h_i r_i² / (n − 2)); intervals with Student's t, n − 2 degrees "
        "of freedom. Only fits with status ok are used; a trend needs 3 of them.",
        "Forecast: the line reaches level L at t = t_0 + (L − a)/b. Its 95 % interval is where the line's 95 % "
        "confidence band crosses L (inverse regression, Fieller): earliest where the band's upper edge reaches L, "
        "latest where its lower edge does. The band of the line, not the prediction band of a new fit, because the "
        "level applies to the subsidence itself. When the slope is not significantly above zero the interval is "
        "not bounded.",
        f"Status of a level: exceeded when the latest used fit is at or above it; forecast when the line reaches "
        f"it within the horizon ({horizon_days:g} days after the latest record); otherwise not reached within "
        "the horizon. xh-report trend exits 1 when a danger level is exceeded, 3 for bad input.",
        f"Record times from --timestamp-from {data.timestamp_from}; series from --group-by {data.group_by}."])
    rep.paragraph("Inputs: " + ", ".join(data.inputs), cls="meta")
    rep.paragraph(f"Command: {command}", cls="meta")
    summary = {
        "command": command, "xh_dae_version": __version__, "inputs": data.inputs,
        "timestamp_from": data.timestamp_from, "group_by": data.group_by, "robust": data.robust,
        "levels_m": data.levels, "level_sources": data.level_sources, "horizon_days": horizon_days,
        "fits": n_fits, "fits_used": n_used, "danger_exceeded": data.danger_exceeded,
        "exit_code": 1 if data.danger_exceeded else 0,
        "series": [{"name": s.name, "fits": len(s.points), "used": int(s.used.sum()), "note": s.note,
                    "latest": format_timestamp(s.latest.time) if s.latest else None,
                    "latest_m": s.latest.value if s.latest else None,
                    "trend": None if s.trend is None else {
                        "t_ref": format_timestamp(s.trend.t_ref), "intercept_m": s.trend.intercept,
                        "slope_m_per_s": s.trend.slope, "slope_mm_per_year": s.trend.slope * YEAR * 1e3,
                        "cov": s.trend.cov.tolist(), "variance_factor": s.trend.phi,
                        "weighted_chi2_per_dof": s.trend.phi_raw, "t_quantile": s.trend.quantile,
                        "between_scatter_m": s.trend.between, "iterations": s.trend.iterations,
                        "outliers": int(s.trend.outliers.sum())}} for s in data.series],
        "forecasts": frows, "outputs": ["trend.csv", "forecast.csv", "trend.png", "summary.json", "index.html"]}
    to_json(summary)  # fail here, not half-way through writing, if something is not serialisable
    footer = f"xh-dae {__version__} · {command}"
    return TrendReport(rep, {"trend.png": png}, {"trend.csv": table, "forecast.csv": _forecast_table(frows)},
                       summary, footer)
