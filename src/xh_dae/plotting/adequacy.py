"""Figure of a fit's model adequacy: the residual over crank angle (``residuals.png``).

Reads the summary of :func:`xh_dae.estimation.adequacy.model_adequacy`; computes nothing but
the residual itself.
"""

from __future__ import annotations

import re

import numpy as np

from .style import crank_angle_axis, new_figure


def _name(label: str) -> str:
    """A channel label without its unit: ``"a_y3 [m/s^2]"`` -> ``"a_y3"``."""
    return re.sub(r"\s*\[[^\]]*\]\s*$", "", label) or label


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def plot_residuals(angles_rad, measured: dict, fitted: dict, sigma: dict, adequacy: dict):
    """Residual (fitted − measured) [m/s²] over crank angle [deg], one panel per channel.

    Samples from all revolutions are folded onto one (crank angle modulo 360°) and drawn as
    small semi-transparent dots; over them the per-segment RMS as a ± step line, reference
    lines at ±σ and ±3σ (σ the noise level the fit assumed), and the worst segments shaded
    when they are notable misfits (RMS/σ at least the summary's ``notable_segment_sigma``:
    shading the largest of 36 noise-level segments would point at nothing).
    A model that explains the data keeps the step line near σ everywhere; a model error shows
    as segments well above it.

    Parameters
    ----------
    angles_rad
        Crank angle of each sample [rad], any real value.
    measured, fitted
        Channel label -> samples [m/s²], as given to ``model_adequacy``.
    sigma
        Channel label -> noise standard deviation [m/s²].
    adequacy
        The dict returned by :func:`xh_dae.estimation.adequacy.model_adequacy` (its
        ``segments``, ``worst_segments``, ``notable_segment_sigma`` and χ² are drawn).

    Returns
    -------
    matplotlib.figure.Figure
        One axis per channel (in the order of ``measured``).
    """
    channels = list(measured)
    n = len(channels)
    fig, axes = new_figure(n, 1, figsize=(9.0, 2.9 * n + 0.7), sharex=True)
    deg = np.degrees(np.mod(np.asarray(angles_rad, dtype=float), 2 * np.pi))
    notable_at = float(adequacy.get("notable_segment_sigma", 0.0))
    for k, ch in enumerate(channels):
        ax = axes[k, 0]
        info = adequacy["channels"][ch]
        s = float(sigma[ch])
        res = np.asarray(fitted[ch], dtype=float) - np.asarray(measured[ch], dtype=float)
        notable = [w for w in info["worst_segments"] if w["rms_over_sigma"] >= notable_at]
        for i, w in enumerate(notable):
            ax.axvspan(w["start_deg"], w["end_deg"], color="tab:orange", alpha=0.25, lw=0, zorder=0,
                       label="worst segments" if i == 0 else None)
        ax.plot(deg, res, ".", ms=1.2, color="tab:blue", alpha=0.35, rasterized=True, label="residual")
        segs = info["segments"]
        edges = np.array([g["start_deg"] for g in segs] + [segs[-1]["end_deg"]])
        rms = np.array([np.nan if g["rms_m_s2"] is None else g["rms_m_s2"] for g in segs])
        # stairs: one value per segment between its edges
        ax.stairs(rms, edges, color="tab:red", lw=1.4, baseline=None, zorder=4, label="segment RMS")
        ax.stairs(-rms, edges, color="tab:red", lw=1.4, baseline=None, zorder=4)
        for m, ls, lab in ((1.0, "--", "±σ"), (3.0, ":", "±3σ")):
            ax.axhline(m * s, color="k", ls=ls, lw=0.8, zorder=3, label=lab)
            ax.axhline(-m * s, color="k", ls=ls, lw=0.8, zorder=3)
        ax.axhline(0.0, color="k", lw=0.5)
        name = _name(ch)
        ax.set_ylabel(f"{name} residual [m/s$^2$]")
        ax.set_title(f"{name}: fitted − measured, RMS {_fmt(info['rms_m_s2'])} m/s$^2$ "
                     f"= {info['rms_over_sigma']:.2f} σ (σ = {s:.3g} m/s$^2$)", fontsize=9)
        crank_angle_axis(ax, label="crank angle [deg]")
        if k == 0:
            ax.legend(fontsize=7, loc="upper right", markerscale=5, ncol=5)
    chi2, lim = adequacy.get("chi2_reduced"), adequacy.get("chi2_max")
    verdict = "explains the data to the noise level" if adequacy.get("adequate") else "model error"
    fig.suptitle(f"Residual vs crank angle: reduced χ² {_fmt(chi2)}"
                 + (f" (limit {_fmt(lim)})" if lim is not None else "") + f", {verdict}", fontsize=10)
    return fig
