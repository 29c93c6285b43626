"""Figures of the sensitivity report (``xh-report sensitivity``).

Every function takes SI quantities (angles in radians, the swept parameter in its SI unit)
and returns a new Matplotlib ``Figure`` (object-oriented API, no pyplot). Axes show degrees
and a display unit for the parameter (:func:`display_unit`: mm for lengths, bar for
pressures, the SI unit otherwise). Branch j is drawn in colour ``C{(j + 3) % 10}`` as in the
paper report's Fig 8(b); births and deaths are marked ✱ with a dashed vertical line.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.rodload import API618_MIN_REVERSAL_DEG, API618_MIN_REVERSE_PEAK_PERCENT
from .style import new_figure

EVENT_STYLE = {"color": "k", "ls": "--", "lw": 0.9}


def display_unit(unit: str) -> tuple[float, str]:
    """Factor from the SI unit to the display unit, and the display unit's name.

    ``m`` -> mm (1e3), ``Pa`` -> bar (1e-5); anything else is shown as is.
    """
    return {"m": (1e3, "mm"), "Pa": (1e-5, "bar")}.get(unit, (1.0, unit))


def _label(name: str, unit: str) -> str:
    f, u = display_unit(unit)
    return f"{name} [{u}]" if u and u != "-" else name


def _unit_text(unit: str) -> str:
    u = display_unit(unit)[1]
    return "" if u in ("", "-") else u


def branch_colour(j: int) -> str:
    """Colour of the j-th branch (as in the paper report)."""
    return f"C{(j + 3) % 10}"


def _event_lines(ax, events, scale, with_label=True):
    for e in events:
        ax.axvline(e.value * scale, **EVENT_STYLE,
                   label=(f"{e.kind} of {'/'.join(e.branches) or '?'}: {e.count_below} → {e.count_above} jumps"
                          if with_label else None))


def plot_branches(values, branches, events, counts, param: str, unit: str, title: str,
                  window_deg=None, valid=None):
    """Jump angles θ_j(k) of every branch, births/deaths marked, and the jumps per revolution.

    Parameters
    ----------
    values
        The sweep values [SI].
    branches
        :class:`~xh_dae.analysis.branches.Branch` list (``theta`` unwrapped [rad]).
    events
        :class:`~xh_dae.analysis.branches.BranchEvent` list.
    counts
        Jumps per revolution at each sweep value.
    param, unit
        Name and SI unit of the swept parameter.
    title
        Figure title.
    window_deg
        ``(lo, hi)``: zoom the angle axis into this window [deg] (only branches that enter it are
        drawn, and the count panel is left out).
    valid
        Mask of sweep points that were computed (failed points are shown as grey ticks).
    """
    scale, _ = display_unit(unit)
    vals = np.asarray(values, dtype=float)
    zoom = window_deg is not None
    if zoom:
        fig, axes = new_figure(1, 1, figsize=(7.2, 4.4))
        ax = axes[0, 0]
    else:
        from matplotlib.figure import Figure  # lazy: matplotlib only when drawing

        fig = Figure(figsize=(7.2, 6.0), layout="constrained")
        ax, cx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
        fig.get_layout_engine().set(h_pad=0.04)
    lo, hi = (math.inf, -math.inf)
    for j, br in enumerate(branches):
        y = np.degrees(br.theta)
        if zoom and not np.any((y >= window_deg[0]) & (y <= window_deg[1])):
            continue
        lo, hi = min(lo, y.min()), max(hi, y.max())
        c = branch_colour(j)
        ax.plot(vals[br.k] * scale, y, color=c, lw=1.8, marker="." if br.k.size < 30 else None,
                label=f"{br.letter} ({'up' if br.direction > 0 else 'down'}-jump)")
        i0 = 0 if not zoom else int(np.argmin(np.abs(y - 0.5 * sum(window_deg))))
        ax.annotate(br.letter, (vals[br.k[i0]] * scale, y[i0]), xytext=(6, 5 if br.direction > 0 else -13),
                    textcoords="offset points",
                    fontsize=10, fontweight="bold", color=c)
    for e in events:
        if math.isfinite(e.theta):
            t = math.degrees(e.theta)
            # show the event angle on the branches' unwrapped scale
            near = [np.degrees(br.theta) for br in branches if br.letter in e.branches]
            if near:
                ref = float(np.concatenate(near).mean())
                t = t + 360.0 * round((ref - t) / 360.0)
            if zoom and not window_deg[0] <= t <= window_deg[1]:
                continue
            ax.plot(e.value * scale, t, "*", color="k", ms=12, mec="w", mew=0.6, zorder=6)
            ax.annotate(f"{e.kind} {'/'.join(e.branches)}\n{param} = {e.value * scale:.6g} {_unit_text(unit)}",
                        (e.value * scale, t), xytext=(8, -22), textcoords="offset points", fontsize=8)
    _event_lines(ax, events, scale, with_label=not zoom)
    if valid is not None and not np.all(valid):
        bad = vals[~np.asarray(valid)] * scale
        ax.plot(bad, np.full(bad.size, lo if np.isfinite(lo) else 0.0), "|", color="0.5", ms=12,
                label="failed sweep point")
    if zoom:
        if np.isfinite(lo):
            pad = max(0.5, 0.08 * (hi - lo))
            ax.set_ylim(max(lo - pad, window_deg[0] - 5), min(hi + pad, window_deg[1] + 5))
        ax.set_xlabel(_label(param, unit))
    elif np.isfinite(lo):
        ax.set_ylim(min(lo, 0.0) - 5, max(hi, 360.0) + 5)
        ax.set_yticks(np.arange(45 * math.floor(min(lo, 0) / 45), 45 * math.ceil(max(hi, 360) / 45) + 1, 45))
    ax.set_ylabel("jump angle [deg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7.5, loc="best", framealpha=0.9, ncol=2)
    ax.set_title(title)
    if not zoom:
        cnt = np.asarray(counts, dtype=float)
        if valid is not None:
            cnt = np.where(valid, cnt, np.nan)
        cx.step(vals * scale, cnt, where="mid", color="k", lw=1.4)
        _event_lines(cx, events, scale, with_label=False)
        cx.set_ylabel("jumps per rev.")
        cx.set_xlabel(_label(param, unit))
        finite = cnt[np.isfinite(cnt)]
        top = int(finite.max()) if finite.size else 1
        cx.set_ylim(-0.3, top + 0.7)
        cx.set_yticks(range(0, top + 1, 2 if top > 6 else 1))
        cx.grid(True, alpha=0.3)
    return fig


def plot_sensitivity_check(values, branches, ad, fd, rel, events, param: str, unit: str, target: float,
                           title: str):
    """dθ_j/dk by AD (lines) and by central finite differences (markers); their relative difference.

    Parameters
    ----------
    values
        Sweep values [SI].
    branches
        The branches (``k`` indices into ``values``).
    ad, fd, rel
        Per branch (same order), arrays along the branch: dθ/dk by AD and by FD [rad per SI
        unit], and the relative difference [-].
    target
        Acceptance threshold of the relative difference (drawn as a line).
    """
    scale, u = display_unit(unit)
    vals = np.asarray(values, dtype=float)
    fig, axes = new_figure(2, 1, figsize=(7.2, 6.4), sharex=True)
    ax, bx = axes[:, 0]
    fig.get_layout_engine().set(h_pad=0.04)
    per_unit = (u if u and u != "-" else "1")
    all_ad = []
    for j, (br, a, f) in enumerate(zip(branches, ad, fd)):
        c = branch_colour(j)
        x = vals[br.k] * scale
        ya, yf = np.degrees(a) / scale, np.degrees(f) / scale
        all_ad.append(np.abs(ya[np.isfinite(ya)]))
        ax.plot(x, ya, color=c, lw=1.6, label=f"{br.letter}: AD (implicit function)")
        step = max(1, br.k.size // 40)
        ax.plot(x[::step], yf[::step], "o", color=c, ms=4, mfc="none", mew=1.0,
                label=f"{br.letter}: central FD" if j == 0 else None)
    a = np.concatenate(all_ad) if all_ad else np.zeros(0)
    if a.size and a.max() > 20 * max(np.median(a), 1e-300):
        ax.set_yscale("symlog", linthresh=max(float(np.median(a)), 1e-12))
    ax.axhline(0, color="k", lw=0.6)
    _event_lines(ax, events, scale, with_label=False)
    ax.set_ylabel(f"dθ/d{param} [deg/{per_unit}]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7.5, loc="best", framealpha=0.9, ncol=2)
    ax.set_title(title)
    floor = 1e-17
    for j, (br, r) in enumerate(zip(branches, rel)):
        bx.semilogy(vals[br.k] * scale, np.maximum(r, floor), ".-", color=branch_colour(j), lw=1.0, ms=3,
                    label=br.letter)
    bx.axhline(target, color="tab:red", ls=":", lw=1.2, label=f"target {target:g}")
    _event_lines(bx, events, scale, with_label=False)
    bx.set_ylabel("|AD − FD| / max(|AD|, |FD|)")
    bx.set_xlabel(_label(param, unit))
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7.5, loc="best", ncol=3)
    return fig


def plot_rod_load(values, reversal_deg, peak_reverse_percent, param: str, unit: str, title: str, events=()):
    """API 618 rod-load reversal along the sweep: degrees of reversal and peak reverse load [%]."""
    scale, _ = display_unit(unit)
    x = np.asarray(values, dtype=float) * scale
    fig, axes = new_figure(2, 1, figsize=(7.2, 5.4), sharex=True)
    ax, bx = axes[:, 0]
    fig.get_layout_engine().set(h_pad=0.04)
    ax.plot(x, reversal_deg, color="C0", lw=1.6, label="reversal (shorter of compression/tension)")
    ax.axhline(API618_MIN_REVERSAL_DEG, color="tab:red", ls=":", lw=1.2,
               label=f"API 618 minimum {API618_MIN_REVERSAL_DEG:g}°")
    ax.set_ylabel("rod-load reversal [deg]")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title)
    bx.plot(x, peak_reverse_percent, color="C1", lw=1.6, label="peak reverse load / peak load")
    bx.axhline(API618_MIN_REVERSE_PEAK_PERCENT, color="tab:red", ls=":", lw=1.2,
               label=f"API 618 minimum {API618_MIN_REVERSE_PEAK_PERCENT:g} %")
    bx.set_ylabel("peak reverse load [%]")
    bx.set_ylim(bottom=0)
    bx.set_xlabel(_label(param, unit))
    bx.grid(True, alpha=0.3)
    bx.legend(fontsize=8, loc="best")
    for e in events:
        for a in (ax, bx):
            a.axvline(e.value * scale, **EVENT_STYLE)
    return fig


def _edges(v):
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_map_counts(values, values2, counts, param, unit, param2, unit2, title: str):
    """Heatmap of the number of jumps per revolution over a 2-D sweep (``counts[i2, i1]``)."""
    s1, _ = display_unit(unit)
    s2, _ = display_unit(unit2)
    from matplotlib.colors import BoundaryNorm, ListedColormap  # lazy: matplotlib only when drawing

    fig, axes = new_figure(1, 1, figsize=(7.2, 5.0))
    ax = axes[0, 0]
    cnt = np.asarray(counts, dtype=float)
    finite = cnt[np.isfinite(cnt)]
    top = int(finite.max()) if finite.size else 1
    levels = np.arange(-0.5, top + 1.5, 1.0)
    from matplotlib import colormaps  # lazy: matplotlib only when drawing

    cmap = ListedColormap(colormaps["viridis"](np.linspace(0.05, 0.95, levels.size - 1)))
    m = ax.pcolormesh(_edges(values) * s1, _edges(values2) * s2, cnt, cmap=cmap,
                      norm=BoundaryNorm(levels, cmap.N), shading="flat")
    present = sorted({int(c) for c in finite})
    cb = fig.colorbar(m, ax=ax, ticks=present)
    cb.set_label("jumps per revolution")
    ax.set_xlabel(_label(param, unit))
    ax.set_ylabel(_label(param2, unit2))
    ax.set_title(title)
    return fig


def plot_map_angle(values, values2, theta, letter: str, param, unit, param2, unit2, title: str):
    """Heatmap of one branch's jump angle [deg] over a 2-D sweep (NaN where it does not exist)."""
    s1, _ = display_unit(unit)
    s2, _ = display_unit(unit2)
    fig, axes = new_figure(1, 1, figsize=(7.2, 5.0))
    ax = axes[0, 0]
    y = np.degrees(np.asarray(theta, dtype=float))
    m = ax.pcolormesh(_edges(values) * s1, _edges(values2) * s2, np.ma.masked_invalid(y), cmap="viridis",
                      shading="flat")
    if np.isfinite(y).sum() > 4:
        try:
            cs = ax.contour(np.asarray(values) * s1, np.asarray(values2) * s2, np.ma.masked_invalid(y),
                            colors="w", linewidths=0.6, levels=8)
            ax.clabel(cs, fontsize=7, fmt="%.1f°")
        except (ValueError, TypeError):  # too few finite values for contours
            pass
    cb = fig.colorbar(m, ax=ax)
    cb.set_label(f"jump angle {letter} [deg]")
    ax.set_facecolor("0.85")
    ax.set_xlabel(_label(param, unit))
    ax.set_ylabel(_label(param2, unit2))
    ax.set_title(title)
    return fig
