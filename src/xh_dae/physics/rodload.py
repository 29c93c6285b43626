"""API 618-style rod-load reversal of the combined (gas + inertia) load at the crosshead pin.

The combined rod load is the horizontal force the conrod exerts on the crosshead pin,
``F_x = m3 ẍ3 + F_h`` (compression positive: toward the head end on the crosshead, i.e. the rod
pushed toward the crank). API 618 (5th ed., §6.6) asks that it *reverses* every revolution —
so that the crosshead-pin bushing is lubricated from both sides — for at least 15° of crank
angle, with a peak reverse load of at least 3 % of the peak load in the other direction.

This module finds the sign changes of F_x (refined by a bracketing root finder, so the
durations are exact, not grid-quantised) and reports:

* degrees of crank angle in compression and in tension; the *reversal* is the shorter one;
* peak compression and peak tension [N]; peak reverse load as % of the peak load.

Three entry points share one computation (:func:`reversal_from_crossings`):

* :func:`rod_load_sweep` — the quasi-static F_x for many values of one parameter, vectorised
  over the values (the sensitivity report's sweep);
* :func:`rod_load_reversal` — one parameter set, the one-value case of :func:`rod_load_sweep`;
* :func:`rod_load_reversal_sampled` — a sampled F_x over one revolution (e.g. the DAE's output),
  crossings refined on the local cubic interpolant of the samples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..numerics.crossings import sign_changes
from ..numerics.roots import refine_brackets
from .forces import quasi_static_forces

#: API 618 5th edition minimums (§6.6.3): reversal duration and relative reverse peak
API618_MIN_REVERSAL_DEG = 15.0
API618_MIN_REVERSE_PEAK_PERCENT = 3.0

TWO_PI = 2.0 * math.pi
#: elements per vectorised block of the rod-load grid (the temporaries stay in the CPU cache)
ROD_LOAD_BLOCK = 65536
#: fields of :func:`rod_load_sweep` (one array each over the sweep values)
ROD_LOAD_FIELDS = ("compression_deg", "tension_deg", "reversal_deg", "peak_compression_N", "peak_tension_N",
                   "peak_reverse_percent", "meets_api618")


@dataclass
class RodLoadReversal:
    """Rod-load reversal summary over one revolution (see module doc)."""

    compression_deg: float
    tension_deg: float
    reversal_deg: float
    peak_compression_N: float
    peak_tension_N: float
    peak_reverse_percent: float
    reversal_angles_deg: list
    meets_api618: bool

    def to_dict(self) -> dict:
        return asdict(self)


def reversal_from_crossings(fx: np.ndarray, kk: np.ndarray, roots: np.ndarray, rising: np.ndarray,
                            angles: bool = False) -> dict:
    """Rod-load reversal of K revolutions from their sampled F_x and its sign changes.

    Parameters
    ----------
    fx
        F_x [N] on a crank-angle grid over one revolution, shape (K, G) (the peaks come from it).
    kk, roots, rising
        For every sign change: the revolution it belongs to (0..K−1), its crank angle [rad] in
        [0, 2π], and True where F_x goes from tension to compression.
    angles
        Also return ``reversal_angles_deg``: per revolution the sorted crossing angles [deg].

    Returns
    -------
    dict
        Field name (:data:`ROD_LOAD_FIELDS`) -> array of length K (and ``reversal_angles_deg``,
        a list of arrays, if asked). The compression duration is summed from each rising
        crossing to the next crossing (cyclically); with fewer than two crossings it is 360° or
        0° according to the sign of F_x.
    """
    fx = np.atleast_2d(fx)
    n_k = fx.shape[0]
    pos = fx >= 0
    comp = np.where(pos.all(axis=1), 360.0, 0.0)
    kk, roots, rising = np.asarray(kk, dtype=int), np.asarray(roots, dtype=float), np.asarray(rising, dtype=bool)
    n = np.bincount(kk, minlength=n_k) if kk.size else np.zeros(n_k, dtype=int)
    if kk.size:
        o = np.lexsort((roots, kk))
        kk, roots, rising = kk[o], roots[o], rising[o]
        start = np.concatenate([[0], np.cumsum(n)[:-1]])
        nxt = np.arange(kk.size) + 1
        last = nxt == start[kk] + n[kk]
        nxt = np.where(last, start[kk], nxt)
        span = roots[nxt] + np.where(last, TWO_PI, 0.0) - roots
        c = np.bincount(kk[rising], weights=span[rising], minlength=n_k)
        comp = np.where(n > 1, np.degrees(c), comp)
    tens = 360.0 - comp
    peak_c = np.maximum(fx.max(axis=1), 0.0)
    peak_t = np.maximum(-fx.min(axis=1), 0.0)
    rev = np.minimum(comp, tens)
    major = np.where(comp >= tens, peak_c, peak_t)
    minor = np.where(comp >= tens, peak_t, peak_c)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = np.where(major > 0, 100.0 * minor / major, 0.0)
    out = {"compression_deg": comp, "tension_deg": tens, "reversal_deg": rev, "peak_compression_N": peak_c,
           "peak_tension_N": peak_t, "peak_reverse_percent": pct,
           "meets_api618": (rev >= API618_MIN_REVERSAL_DEG) & (pct >= API618_MIN_REVERSE_PEAK_PERCENT)}
    if angles:
        out["reversal_angles_deg"] = np.split(np.degrees(roots), np.cumsum(n)[:-1]) if kk.size else \
            [np.zeros(0) for _ in range(n_k)]
    return out


def rod_load_sweep(p, param: str, values, grid: int = 3600, angles: bool = False) -> dict:
    """API 618 rod-load reversal of the quasi-static F_x at every value of ``param``, vectorised.

    Combined rod load F_x = m3 ẍ3 + F_h on a grid of ``grid`` crank angles for all values in
    one broadcast (in cache-sized blocks); its sign changes refined to 1e-10 rad; then
    :func:`reversal_from_crossings`.

    Parameters
    ----------
    p
        Parameter mapping.
    param
        The parameter that varies (any numeric parameter).
    values
        Its values.
    grid
        Crank-angle grid points per revolution.
    angles
        Also return ``reversal_angles_deg`` (list of arrays, one per value).

    Returns
    -------
    dict
        Field name (:data:`ROD_LOAD_FIELDS`) -> array over the values.
    """
    vals = np.atleast_1d(np.asarray(values, dtype=float))
    theta = np.linspace(0.0, TWO_PI, grid + 1)
    fx = np.empty((vals.size, theta.size))  # (K, grid + 1), in cache-sized blocks of rows
    block = max(1, ROD_LOAD_BLOCK // theta.size)
    for i in range(0, vals.size, block):
        fx[i:i + block] = quasi_static_forces(theta[None, :], {**dict(p), param: vals[i:i + block, None]}).F_x
    pos = fx >= 0
    kk, ii = np.nonzero(pos[:, :-1] != pos[:, 1:])
    roots = rising = np.zeros(0)
    if kk.size:
        roots, _ = refine_brackets(
            lambda t, i: quasi_static_forces(t, {**dict(p), param: vals[kk[i]]}).F_x,
            theta[ii], theta[ii + 1], fx[kk, ii], fx[kk, ii + 1], xtol=1e-10)
        rising = pos[kk, ii + 1]
    return reversal_from_crossings(fx, kk, roots, rising, angles=angles)


def _reversal(fields: dict, i: int = 0) -> RodLoadReversal:
    return RodLoadReversal(
        compression_deg=float(fields["compression_deg"][i]), tension_deg=float(fields["tension_deg"][i]),
        reversal_deg=float(fields["reversal_deg"][i]), peak_compression_N=float(fields["peak_compression_N"][i]),
        peak_tension_N=float(fields["peak_tension_N"][i]),
        peak_reverse_percent=float(fields["peak_reverse_percent"][i]),
        reversal_angles_deg=[float(x) for x in fields["reversal_angles_deg"][i]],
        meets_api618=bool(fields["meets_api618"][i]))


def rod_load_reversal(p, grid: int = 3600) -> RodLoadReversal:
    """Rod-load reversal of the quasi-static combined rod load ``F_x`` (module doc).

    The one-value case of :func:`rod_load_sweep` (the same numbers to the last bit).
    """
    return _reversal(rod_load_sweep(p, "subsidence", [p["subsidence"]], grid=grid, angles=True))


def rod_load_reversal_sampled(theta, fx) -> RodLoadReversal:
    """Rod-load reversal of a sampled F_x over one revolution (e.g. a DAE's output).

    Parameters
    ----------
    theta
        Increasing crank angles [rad] covering one revolution, 0 … 2π inclusive.
    fx
        F_x [N] at those angles.

    Notes
    -----
    Sign changes are refined on the cubic through the four nearest samples
    (:func:`xh_dae.numerics.crossings.sign_changes`); the peaks are the largest samples.
    """
    theta, fx = np.asarray(theta, dtype=float), np.asarray(fx, dtype=float)
    roots, falling = sign_changes(theta, fx)
    roots = np.mod(roots, TWO_PI)
    f = reversal_from_crossings(fx[None, :], np.zeros(roots.size, dtype=int), roots, ~falling, angles=True)
    return _reversal(f)
