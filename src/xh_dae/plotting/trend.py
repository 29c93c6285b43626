"""The subsidence trend figure of ``xh-report trend`` (``trend.png``): one panel per series."""

from __future__ import annotations

import math

import numpy as np

from ..timestamps import format_date, to_datetime
from .style import new_figure

#: colours of the levels
LEVEL_COLORS = {"alarm": "tab:orange", "danger": "tab:red"}


def _dates(seconds):
    from matplotlib import dates as mdates  # lazy: matplotlib only when drawing

    return mdates.date2num([to_datetime(s) for s in np.atleast_1d(seconds)])


def plot_trend(series, levels: dict, scale: float = 1e3, unit: str = "mm", title: str | None = None):
    """d with its 95 % intervals against time, the trend with its 95 % band, levels and forecasts.

    Parameters
    ----------
    series
        :class:`~xh_dae.reports.trend.SeriesResult` objects (points, ``used``, ``trend``,
        ``forecasts``).
    levels
        ``{"alarm": m, "danger": m}`` (either may be missing).
    scale, unit
        Factor from metres to the plotted unit, and its name.
    title
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Fits used by the trend as blue circles with their 95 % intervals; down-weighted ones
        (robust weight < 1) hollow, outliers (|z| > 3) as red squares; fits not used (not
        converged, unidentifiable) as grey diamonds. The line and its 95 % confidence band run to
        the end of the horizon; each level is a dashed line, a forecast crossing a marker on it
        with its 95 % interval as a bar.
    """
    from matplotlib import dates as mdates  # lazy: matplotlib only when drawing

    n = max(len(series), 1)
    fig, axes = new_figure(n, 1, figsize=(9.5, 3.9 * n + 0.6), sharex=True)
    for ax, s in zip(axes[:, 0], series):
        pts = s.points
        t = np.array([p.time for p in pts])
        v = np.array([p.value for p in pts]) * scale
        lo = np.array([p.lo for p in pts]) * scale
        hi = np.array([p.hi for p in pts]) * scale
        used = s.used
        shown = np.isfinite(t) & np.isfinite(v)
        other = shown & ~used
        if other.any():
            x = _dates(t[other])
            ax.errorbar(x, v[other], yerr=[v[other] - lo[other], hi[other] - v[other]], fmt="D", color="0.55",
                        mfc="white", ms=5, capsize=2, label="fit not used (not converged / unidentifiable)")
        if s.trend is not None and used.any():
            tr = s.trend
            end = max(f.horizon_end for f in s.forecasts) if s.forecasts else float(np.max(t[used]))
            grid = np.linspace(tr.t_ref, end, 300)
            blo, bhi = tr.band(grid)
            xg = _dates(grid)
            ax.fill_between(xg, blo * scale, bhi * scale, color="tab:blue", alpha=0.15, lw=0,
                            label="trend, 95 % confidence band")
            ax.plot(xg, tr.value(grid) * scale, "-", color="tab:blue", lw=1.2)
            ax.axvline(_dates(float(np.max(t[used])))[0], color="0.5", lw=0.9, ls=":", label="latest record")
            w = tr.robust_weights
            idx = np.flatnonzero(used)
            out = tr.outliers
            for kind, sel, style in (
                    ("fit (95 % interval)", (w >= 1 - 1e-12) & ~out, dict(fmt="o", color="tab:blue", ms=5)),
                    ("fit down-weighted (robust weight < 1)", (w < 1 - 1e-12) & ~out,
                     dict(fmt="o", color="tab:blue", mfc="white", ms=5)),
                    ("outlier (|z| > 3), down-weighted", out, dict(fmt="s", color="tab:red", mfc="white", ms=6))):
                k = idx[sel]
                if k.size:
                    ax.errorbar(_dates(t[k]), v[k], yerr=[v[k] - lo[k], hi[k] - v[k]], capsize=2, label=kind,
                                **style)
        elif used.any():
            k = np.flatnonzero(used)
            ax.errorbar(_dates(t[k]), v[k], yerr=[v[k] - lo[k], hi[k] - v[k]], fmt="o", color="tab:blue", ms=5,
                        capsize=2, label="fit (95 % interval)")
        for name, level in levels.items():
            if level is None:
                continue
            color = LEVEL_COLORS.get(name, "k")
            ax.axhline(level * scale, color=color, ls="--", lw=1.1, label=f"{name} level {level * scale:g} {unit}")
            f = next((f for f in s.forecasts if f.level_name == name), None)
            c = f.crossing if f is not None else None
            if f is not None and f.status == "exceeded":
                ax.annotate(f"{name} level exceeded", (1.0, level * scale), xycoords=("axes fraction", "data"),
                            xytext=(-4, 4), textcoords="offset points", ha="right", va="bottom", color=color,
                            fontsize=10, fontweight="bold")
            elif f is not None and f.status in ("forecast", "reached by the trend") and c is not None:
                x0 = _dates(c.time)[0]
                lo_t = c.lo if math.isfinite(c.lo) else c.time
                hi_t = min(c.hi, f.horizon_end) if math.isfinite(c.hi) else f.horizon_end
                ax.plot([_dates(lo_t)[0], _dates(hi_t)[0]], [level * scale] * 2, "-", color=color, lw=4, alpha=0.45,
                        solid_capstyle="butt")
                ax.plot([x0], [level * scale], "v", color=color, ms=9, mec="k", mew=0.6)
                span = (f"\n95 %: {_date(c.lo) if math.isfinite(c.lo) else 'open'} – "
                        f"{_date(c.hi) if math.isfinite(c.hi) else 'no bound'}")
                ax.annotate(f"{name}: {_date(c.time)}{span}", (x0, level * scale), xytext=(0, 9),
                            textcoords="offset points", ha="center", va="bottom", color=color, fontsize=10,
                            fontweight="bold")
        ax.set_ylabel(f"subsidence d [{unit}]", fontsize=11)
        ax.tick_params(labelsize=10)
        ax.grid(alpha=0.3)
        ax.set_title(s.label, fontsize=11, loc="left")
        ax.legend(fontsize=9, loc="upper left", framealpha=0.9)
        ax.set_ylim(bottom=0)
    ax = axes[-1, 0]
    ax.xaxis.set_major_locator(mdates.AutoDateLocator(minticks=5, maxticks=12))
    ax.xaxis.set_major_formatter(mdates.DateFormatter("%Y-%m-%d"))
    for lab in ax.get_xticklabels():
        lab.set_rotation(30)
        lab.set_ha("right")
    ax.set_xlabel("record time [UTC]", fontsize=11)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _date(seconds: float) -> str:
    return format_date(seconds)
