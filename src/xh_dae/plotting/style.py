"""Shared figure helpers: new figures without pyplot, jump-angle markers, degree axes."""

from __future__ import annotations


def new_figure(nrows: int = 1, ncols: int = 1, figsize=(7.0, 4.0), sharex: bool = False):
    """A Matplotlib ``Figure`` with a grid of axes, created without pyplot (no display)."""
    from matplotlib.figure import Figure  # lazy: matplotlib only when drawing

    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def crank_angle_axis(ax, label: str = "crank angle [deg]") -> None:
    """Format ``ax``'s x axis for one revolution in degrees (ticks every 45 deg)."""
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 45))
    ax.set_xlabel(label)
    ax.grid(True, alpha=0.3)


def mark_angles(ax, angles_deg, labels=None, color="tab:red", **kw) -> None:
    """Vertical dashed lines at ``angles_deg``, optionally labelled at the top."""
    for i, a in enumerate(angles_deg):
        ax.axvline(a, color=color, ls="--", lw=0.9, **kw)
        if labels is not None:
            ax.annotate(labels[i], (a, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -12),
                        textcoords="offset points", color=color, fontsize=9)


def jump_labels(n: int) -> list[str]:
    """Letters A, B, C, ... for the jumps of one revolution, as in the paper."""
    return [chr(ord("A") + i) if i < 26 else f"J{i + 1}" for i in range(n)]
