"""Figures of the monitoring view (``xh-report monitor``): one crank-angle axis for everything.

* :func:`plot_overview` — per channel every revolution (grey; beyond :data:`MAX_OVERLAY` revolutions a
  band from the smallest to the largest value and that many of them) and their mean (black) with the DAE's
  curve, then the cylinder pressure and the combined rod load; model and detected angles marked on
  every panel, segments over their limit shaded;
* :func:`plot_impact_zooms` — ±:data:`ZOOM_DEG` around every model impact, so that the onset of each
  measured pulse can be read against the model's impact angle;
* :func:`plot_segments` — peak |a| and RMS per 10° segment over all revolutions, limits and
  exceedances, and (with several revolutions) the peak per revolution and segment as a map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import columns as C
from .style import crank_angle_axis, jump_labels, new_figure

#: half width of an impact zoom [deg]
ZOOM_DEG = 8.0
#: revolutions drawn as lines at the most (more: a min-max band and this many lines)
MAX_OVERLAY = 40
#: marker colours: quasi-static jumps, DAE lift-offs, DAE impacts, detected impacts
COLORS = {"jump": "tab:purple", "liftoff": "tab:green", "impact": "tab:red", "detected": "tab:blue",
          "exceeded": "tab:red"}


def _marks(ax, data, labels: bool = False) -> None:
    """Model angles as vertical lines (jumps dashed, lift-offs dotted, impacts solid)."""
    ev = data.events
    for i, a in enumerate(ev.jump_angles_deg):
        ax.axvline(a, color=COLORS["jump"], ls="--", lw=1.0)
        if labels:
            ax.annotate(jump_labels(len(ev.jump_angles_deg))[i], (a, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(2, -12), textcoords="offset points", color=COLORS["jump"], fontsize=10)
    for a in ev.liftoff_angles_deg:
        ax.axvline(a, color=COLORS["liftoff"], ls=":", lw=1.4)
    for a in ev.all_impact_angles_deg:
        ax.axvline(a, color=COLORS["impact"], ls="-", lw=0.9, alpha=0.8)


def _detected(ax, data) -> None:
    """Detected impact onsets as triangles along the top of ``ax``."""
    d = data.detected
    if len(d):
        ax.plot(d.angle_deg, np.full(len(d), 0.97), "v", color=COLORS["detected"], ms=8,
                transform=ax.get_xaxis_transform(), clip_on=False)


def _exceeded_segments(data, label) -> list[int]:
    """Segments whose overall peak of channel ``label`` is above its limit."""
    lim = data.limits.get(label)
    if lim is None:
        return []
    t = data.segments
    several = len(data.channels) > 1
    pre = f"{C.name_of(label)} " if several else ""
    rows = t[t["revolution"] == "all"]
    return [int(s) for s, e in zip(rows["segment"], rows[f"{pre}exceeded"]) if e]


def _revolutions(ax, x, rows) -> None:
    """The revolutions as thin grey lines in one collection: all of them up to :data:`MAX_OVERLAY`, else that
    many evenly spread, over a band from the smallest to the largest value of all (rendering hundreds of
    translucent lines takes minutes and shows no more)."""
    from matplotlib.collections import LineCollection  # lazy: matplotlib only when drawing

    if rows.shape[0] > MAX_OVERLAY:
        ax.fill_between(x, rows.min(axis=0), rows.max(axis=0), color="0.8", lw=0)
        rows = rows[np.linspace(0, rows.shape[0] - 1, MAX_OVERLAY).round().astype(int)]
    if rows.size:
        segs = np.stack([np.broadcast_to(x, rows.shape), rows], axis=-1)
        ax.add_collection(LineCollection(segs, colors="0.55", linewidths=0.6, alpha=0.45))
        ax.update_datalim(segs.reshape(-1, 2))
        ax.autoscale_view()


def _channel_panel(ax, data, label, lo=0.0, hi=360.0) -> None:
    per, mean = data.per_rev[label], data.mean[label]
    g = data.grid_deg
    sel = (g >= lo) & (g <= hi)
    _revolutions(ax, g[sel], per[:, sel])
    ax.plot(g[sel], mean[sel], color="k", lw=1.0, zorder=3, label=f"mean of {per.shape[0]} revolutions")
    ev = data.events
    if label in ev.dae_channels:  # under the mean, wider: both stay visible where they agree
        ma = ev.dae_angle_deg
        s2 = (ma >= lo) & (ma <= hi)
        ax.plot(ma[s2], ev.dae_channels[label][s2], color="tab:orange", lw=2.6, alpha=0.7, zorder=2,
                label="model (DAE)")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)


def _legend_handles():
    from matplotlib.lines import Line2D  # lazy: matplotlib only when drawing

    return [Line2D([], [], color="0.55", lw=0.8, label="each revolution"),
            Line2D([], [], color="k", lw=1.0, label="mean"),
            Line2D([], [], color="tab:orange", lw=2.6, alpha=0.7, label="model (DAE)"),
            Line2D([], [], color=COLORS["jump"], ls="--", label="quasi-static jump"),
            Line2D([], [], color=COLORS["liftoff"], ls=":", lw=1.4, label="DAE lift-off"),
            Line2D([], [], color=COLORS["impact"], label="DAE impact"),
            Line2D([], [], color=COLORS["detected"], marker="v", ls="", ms=8, label="detected impact (onset)")]


def plot_overview(data):
    """Acceleration of every channel, cylinder pressure and rod load against crank angle (module doc)."""
    labels = list(data.channels)
    n = len(labels) + 2
    fig, axes = new_figure(n, 1, figsize=(14.0, 3.0 * n), sharex=True)
    axes = axes[:, 0]
    for ax, label in zip(axes, labels):
        _channel_panel(ax, data, label)
        for s in _exceeded_segments(data, label):
            ax.axvspan(10 * s, 10 * s + 10, color=COLORS["exceeded"], alpha=0.12, lw=0)
        _marks(ax, data, labels=ax is axes[0])
        if label == data.detected.channel:
            _detected(ax, data)
    axp = axes[len(labels)]
    styles = {"p_head": ("tab:blue", "head end"), "p_crank": ("tab:cyan", "crank end")}
    for k, v in data.pressure.items():
        axp.plot(data.grid_deg, np.asarray(v) / 1e5, color=styles[k][0], lw=1.4, label=styles[k][1])
    axp.set_ylabel("cylinder pressure [bar]")
    axp.set_title(f"cylinder pressure: {data.pressure_source}", fontsize=10, loc="left")
    axp.legend(fontsize=9, loc="upper right")
    axp.grid(True, alpha=0.3)
    _marks(axp, data)
    axr = axes[-1]
    fx = data.rod_load / 1e3
    axr.plot(data.grid_deg, fx, color="tab:brown", lw=1.4)
    axr.fill_between(data.grid_deg, fx, 0, where=fx < 0, color="tab:brown", alpha=0.15, lw=0)
    axr.axhline(0.0, color="k", lw=0.8)
    for a in data.reversal.reversal_angles_deg:
        axr.plot([a], [0.0], "o", color="tab:brown", ms=6)
    axr.set_ylabel("combined rod load F_x [kN]")
    rv = data.reversal
    axr.set_title(f"combined rod load m3·a3 + F_h (compression > 0): reversal {rv.reversal_deg:.1f}°, "
                  f"reverse load {rv.peak_reverse_percent:.0f} % (API 618: ≥ 15°, ≥ 3 %)", fontsize=10, loc="left")
    _marks(axr, data)
    crank_angle_axis(axr)
    axr.set_xticks(range(0, 361, 30))
    fig.legend(handles=_legend_handles(), fontsize=10, loc="outside upper center", ncol=7)
    axes[0].set_title(f"{Path(data.source).name}: {data.angles.revolutions} revolutions; crank angle from "
                      f"{data.angles.source}", fontsize=10, loc="left")
    return fig


def zoom_centres(data) -> list[float]:
    """Centres [deg] of the impact zooms: the model's impacts, and detected impacts far from any."""
    centres = list(data.events.all_impact_angles_deg)
    for a, dd in zip(data.detected.angle_deg, data.difference_deg):
        if not np.isfinite(dd) or abs(dd) > ZOOM_DEG:
            if all(abs((a - c + 180) % 360 - 180) > ZOOM_DEG for c in centres):
                centres.append(float(a))
    return sorted(centres)


def plot_impact_zooms(data):
    """±:data:`ZOOM_DEG` around each impact (:func:`zoom_centres`) of the impact channel."""
    centres = zoom_centres(data)
    label = data.detected.channel
    n = max(len(centres), 1)
    ncols = min(n, 4)
    nrows = -(-n // ncols)
    fig, axes = new_figure(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows))
    for i, ax in enumerate(axes.ravel()):
        if i >= len(centres):
            ax.set_visible(False)
            continue
        c = centres[i]
        lo, hi = c - ZOOM_DEG, c + ZOOM_DEG
        # the grid is periodic: draw the window shifted by a revolution when it crosses 0 or 360
        for shift in (-360.0, 0.0, 360.0):
            if hi + shift < 0 or lo + shift > 360:
                continue
            _zoom_curves(ax, data, label, lo + shift, hi + shift, -shift)
        for a in data.events.all_impact_angles_deg:
            for s in (-360.0, 0.0, 360.0):
                if lo <= a + s <= hi:
                    ax.axvline(a + s, color=COLORS["impact"], lw=1.0)
        for a in data.events.liftoff_angles_deg:
            for s in (-360.0, 0.0, 360.0):
                if lo <= a + s <= hi:
                    ax.axvline(a + s, color=COLORS["liftoff"], ls=":", lw=1.4)
        shifted = np.concatenate([data.detected.angle_deg + s for s in (-360.0, 0.0, 360.0)])
        shifted = shifted[(shifted >= lo) & (shifted <= hi)]
        ax.plot(shifted, np.full(shifted.size, 0.97), "v", color=COLORS["detected"], ms=8,
                transform=ax.get_xaxis_transform())
        ax.set_xlim(lo, hi)
        ax.set_title(f"impact near {c % 360:.1f}°", fontsize=10)
        ax.set_xlabel("crank angle [deg]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    h = _legend_handles()
    fig.legend(handles=h[:3] + h[4:], fontsize=10, loc="outside upper center", ncol=6)
    return fig


def _zoom_curves(ax, data, label, lo, hi, offset) -> None:
    g = data.grid_deg
    sel = (g >= lo) & (g <= hi)
    _revolutions(ax, g[sel] + offset, data.per_rev[label][:, sel])
    ax.plot(g[sel] + offset, data.mean[label][sel], color="k", lw=1.0, zorder=3)
    ev = data.events
    if label in ev.dae_channels:
        ma = ev.dae_angle_deg
        s2 = (ma >= lo) & (ma <= hi)
        ax.plot(ma[s2] + offset, ev.dae_channels[label][s2], color="tab:orange", lw=2.6, alpha=0.7, zorder=2)


def plot_segments(data):
    """Peak |a| and RMS per segment (all revolutions), limits and exceedances; a map per revolution."""
    from matplotlib.ticker import MaxNLocator  # lazy: matplotlib only when drawing

    labels = list(data.channels)
    t = data.segments
    several = len(labels) > 1
    multi = data.angles.revolutions > 1
    n = len(labels) * (2 if multi else 1)
    fig, axes = new_figure(n, 1, figsize=(14.0, 2.8 * n))
    axes = axes[:, 0]
    rows = t[t["revolution"] == "all"]
    k = rows["segment"].to_numpy(dtype=int)
    for i, label in enumerate(labels):
        pre = f"{C.name_of(label)} " if several else ""
        unit = C.unit_of(label) or "m/s^2"
        ax = axes[i * (2 if multi else 1)]
        peak = rows[f"{pre}peak [{unit}]"].to_numpy(dtype=float)
        rms = rows[f"{pre}rms [{unit}]"].to_numpy(dtype=float)
        exc = rows[f"{pre}exceeded"].to_numpy(dtype=bool) if f"{pre}exceeded" in rows else np.zeros(k.size, bool)
        ax.bar(10 * k + 5, peak, width=8.5, color=np.where(exc, COLORS["exceeded"], "tab:gray"),
               label="peak |a| (all revolutions)")
        ax.plot(10 * k + 5, rms, "o", color="k", ms=4, label="RMS")
        if label in data.limits:
            lim = data.limits[label]
            ax.step(np.r_[10 * k, 360], np.r_[lim, lim[-1]], where="post", color=COLORS["exceeded"], lw=1.2,
                    ls="--", label="limit")
        ax.set_ylabel(f"{C.name_of(label)} [{unit}]")
        n_exc = int(exc.sum())
        ax.set_title(f"{C.name_of(label)} per 10° segment" + (f": {n_exc} segment{'s' * (n_exc != 1)} over the "
                                                              "limit (red)" if label in data.limits else ""),
                     fontsize=10, loc="left")
        ax.legend(fontsize=9, loc="upper right")
        crank_angle_axis(ax)
        ax.set_xticks(range(0, 361, 30))
        if multi:
            bx = axes[i * 2 + 1]
            per = t[t["revolution"] != "all"]
            revs = per["revolution"].to_numpy(dtype=int)
            m = per[f"{pre}peak [{unit}]"].to_numpy(dtype=float).reshape(-1, 36)
            im = bx.imshow(m, aspect="auto", origin="lower", cmap="viridis",
                           extent=(0, 360, revs.min() - 0.5, revs.max() + 0.5), interpolation="nearest")
            if f"{pre}exceeded" in per:
                e = per[f"{pre}exceeded"].to_numpy(dtype=bool).reshape(-1, 36)
                rr, ss = np.nonzero(e)
                bx.plot(10 * ss + 5, revs.min() + rr, "x", color="w", ms=6, mew=1.5)
            # the bar chart shares the colour bar's space, so both crank-angle axes line up
            fig.colorbar(im, ax=[ax, bx], label=f"peak |{C.name_of(label)}| [{unit}]", pad=0.01, fraction=0.03)
            bx.yaxis.set_major_locator(MaxNLocator(integer=True))
            bx.set_ylabel("revolution")
            bx.set_xlabel("crank angle [deg]")
            bx.set_xticks(range(0, 361, 30))
            bx.set_title("peak per revolution and segment" + (" (x: over the limit)" if label in data.limits else ""),
                         fontsize=10, loc="left")
    return fig
