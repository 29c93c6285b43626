"""Figure of a fit: measured and fitted channels over crank angle, residuals below (``fit.png``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .style import crank_angle_axis, new_figure


def plot_fit(result, title: str | None = None, spread=None):
    """Measured (dots) vs fitted (line) for every channel over one revolution, residuals below.

    Samples from several revolutions are folded onto one (crank angle modulo 360°).

    Parameters
    ----------
    result
        A :class:`~xh_dae.estimation.result.FitResult` (uses its ``angles_rad``, ``measured``,
        ``fitted``).
    title
        Figure title (default: the estimates of the physical parameters).
    spread
        A :class:`~xh_dae.estimation.spread.Spread`: a last panel shows the blocks' d with its
        standard error against the revolution, and the main estimate.

    Returns
    -------
    matplotlib.figure.Figure
    """
    channels = list(result.measured)
    n = len(channels)
    extra = 1 if spread is not None and spread.blocks else 0
    fig, axes = new_figure(2 * n + extra, 1, figsize=(9.0, 3.4 * n + 0.6 + 2.0 * extra))
    deg = np.degrees(np.mod(np.asarray(result.angles_rad), 2 * np.pi))
    order = np.argsort(deg)
    for k, ch in enumerate(channels):
        ax, rx = axes[2 * k, 0], axes[2 * k + 1, 0]
        y = np.asarray(result.measured[ch])
        f = np.asarray(result.fitted.get(ch, np.full_like(y, np.nan))) if result.fitted else np.full_like(y, np.nan)
        ax.plot(deg, y, ".", ms=1.5, color="tab:gray", alpha=0.6, label="measured")
        ax.plot(deg[order], f[order], "-", lw=0.9, color="tab:red", label="fitted")
        ax.set_ylabel(ch)
        crank_angle_axis(ax, label="")
        ax.legend(fontsize=8, loc="upper right", markerscale=4)
        res = y - f
        rx.plot(deg, res, ".", ms=1.2, color="tab:blue", alpha=0.6)
        rx.axhline(0.0, color="k", lw=0.6)
        rms = float(np.sqrt(np.nanmean(res ** 2)))
        rx.set_ylabel("residual [m/s$^2$]")
        rx.set_title(f"measured − fitted: RMS {rms:.3g} m/s$^2$", fontsize=9)
        crank_angle_axis(rx)
    if extra:
        plot_spread(spread, result, axes[-1, 0])
    if title is None:
        parts = []
        for name, e in result.estimates.items():
            if e.kind == "nuisance":
                continue
            parts.append(f"{name} = {e.value:.4g} ± {e.stderr:.2g} {e.unit}")
        title = "; ".join(parts)
    fig.suptitle(title, fontsize=9)
    return fig


def plot_spread(spread, result, ax, name: str = "subsidence", scale: float = 1e6, unit: str = "\u00b5m"):
    """The blocks' estimates of ``name`` (± standard error) against their first revolution, with the
    main fit's estimate and its window shaded; returns ``ax``."""
    ok = [b for b in spread.blocks if b["ok"] and name in b["estimates"]]
    k = np.array([b["start_revolution"] for b in ok], dtype=float)
    v = np.array([b["estimates"][name]["value"] for b in ok]) * scale
    se = np.array([b["estimates"][name]["stderr"] for b in ok]) * scale
    ax.errorbar(k, v, yerr=se, fmt="o", ms=3, color="tab:blue", capsize=2, label="block re-fit (± s.e.)")
    main = result.estimates.get(name)
    if main is not None:
        ax.axhline(main.value * scale, color="tab:red", lw=0.9, label="fit of the window")
        ax.axhspan((main.value - main.stderr) * scale, (main.value + main.stderr) * scale, color="tab:red",
                   alpha=0.15, lw=0)
    win = (result.dataset or {}).get("window") or {}
    if win and win.get("revolutions") != "all":
        ax.axvspan(win["start_revolution"] - 0.5, win["start_revolution"] + win["revolutions"] - 0.5,
                   color="tab:gray", alpha=0.15, lw=0, label="fitted window")
    if v.size > 1:
        ax.set_title(f"revolution-to-revolution spread of {name}: std {np.std(v, ddof=1):.3g} {unit} over "
                     f"{v.size} blocks of {spread.options.get('block_revolutions', 1)} revolution(s)", fontsize=9)
    ax.set_xlabel("revolution (from 0)")
    ax.set_ylabel(f"{name} [{unit}]")
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return ax


def plot_fleet(rows, name: str = "subsidence", scale: float = 1e3, unit: str = "mm", title: str | None = None):
    """The fleet plot of ``xh-fit --batch`` (``fleet.png``): one estimate per file with its 95 % interval.

    Parameters
    ----------
    rows
        The batch's rows (:func:`xh_dae.estimation.batch.run_batch`): ``file``, ``status`` and
        ``estimates[name]`` with ``value`` and ``ci95``.
    name, scale, unit
        The plotted parameter (default the subsidence d), the factor to the plotted unit and
        the unit.
    title
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Converged, identifiable fits in blue, fits that did not converge or are unidentifiable
        in orange (squares), files without an estimate as red crosses on the bottom axis, with
        their status.
    """
    n = len(rows)
    fig, axes = new_figure(1, 1, figsize=(max(6.0, min(0.35 * n + 3.0, 18.0)), 4.6))
    ax = axes[0, 0]
    styles = {"ok": ("o", "tab:blue", "converged"), "not converged": ("s", "tab:orange", "not converged"),
              "unidentifiable": ("s", "tab:purple", "unidentifiable")}
    labelled = set()
    for i, r in enumerate(rows):
        e = r.get("estimates", {}).get(name)
        if e is None:
            lab = "no estimate (failed / bad data)" if "failed" not in labelled else None
            labelled.add("failed")
            ax.plot([i], [0.02], "x", color="tab:red", ms=9, mew=2, transform=ax.get_xaxis_transform(), label=lab)
            ax.annotate(r["status"], (i, 0.05), xycoords=("data", "axes fraction"), rotation=90, fontsize=7,
                        color="tab:red", ha="center", va="bottom")
            continue
        marker, color, text = styles.get(r["status"], ("o", "tab:gray", r["status"]))
        v = e["value"] * scale
        lo, hi = e["ci95"][0] * scale, e["ci95"][1] * scale
        ax.errorbar([i], [v], yerr=[[max(v - lo, 0.0)], [max(hi - v, 0.0)]], fmt=marker, color=color, ms=5,
                    capsize=3, label=None if text in labelled else text)
        labelled.add(text)
    ax.set_xticks(range(n))
    labels = [Path(r["file"]).name for r in rows]
    if n <= 60:
        ax.set_xticklabels([lb if len(lb) <= 28 else lb[:25] + "..." for lb in labels], rotation=60, ha="right",
                           fontsize=7)
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_ylabel(f"{name} [{unit}]")
    ax.set_xlabel("file")
    ax.grid(alpha=0.3)
    if labelled:
        ax.legend(fontsize=8, loc="best")
    ok = sum(r["status"] == "ok" for r in rows)
    ax.set_title((title + "\n" if title else "") + f"{name} with 95 % intervals: {n} files, {ok} converged",
                 fontsize=9)
    return fig
