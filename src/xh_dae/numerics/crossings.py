"""Zero crossings of sampled signals, located on a local cubic interpolant of the samples.

Two interpolants, for two kinds of samples:

* **with exact slopes** (f and ḟ at every output time, as a DAE gives them): the piecewise cubic
  Hermite interpolant, C¹ and fourth-order accurate. :func:`hermite_zeros` returns every zero of
  it — also two zeros inside one output step whose ends have the same sign (a hump narrower than
  the step, as two jumps are just before they meet at a fold), which a sign-change scan of the
  samples misses. The roots are those of each interval's cubic polynomial
  (:meth:`scipy.interpolate.PPoly.roots` of a :class:`~scipy.interpolate.CubicHermiteSpline`),
  exact to round-off, not to a bracketing tolerance. :func:`hermite_interpolant` is the same
  interpolant, for its values and derivatives at the roots (the implicit-function theorem on it).
* **values only**: :func:`sign_changes` refines each sign change of the samples on the cubic through
  the four nearest samples (fourth-order accurate for a smooth signal) by the bracketing root
  finder.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from .roots import refine_brackets


def hermite_interpolant(t, f, fdot) -> CubicHermiteSpline:
    """The piecewise cubic Hermite interpolant of (f, ḟ) on the increasing times ``t``.

    Evaluate it as ``H(x)``, its derivatives as ``H(x, 1)``, ``H(x, 2)``; no extrapolation
    (NaN outside ``[t[0], t[-1]]``).
    """
    return CubicHermiteSpline(np.asarray(t, dtype=float), np.asarray(f, dtype=float),
                              np.asarray(fdot, dtype=float), extrapolate=False)


def hermite_zeros(t, f, fdot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every zero of the piecewise cubic Hermite interpolant of (f, ḟ) (module doc).

    Parameters
    ----------
    t
        Increasing sample times.
    f, fdot
        The signal and its exact time derivative at ``t``.

    Returns
    -------
    times, rising, interval : ndarray
        The zeros in increasing order; True where the interpolant goes from negative to
        positive (its slope at the zero is positive); the index i of the interval
        ``[t[i], t[i + 1]]`` holding each zero.
    """
    t = np.asarray(t, dtype=float)
    spline = hermite_interpolant(t, f, fdot)
    roots = spline.roots(discontinuity=False, extrapolate=False)
    roots = np.unique(roots[np.isfinite(roots)])  # NaN follows an identically-zero piece
    rising = spline(roots, 1) > 0
    interval = np.clip(np.searchsorted(t, roots, side="right") - 1, 0, max(t.size - 2, 0))
    return roots, rising, interval.astype(int)


def sign_changes(t, f) -> tuple[np.ndarray, np.ndarray]:
    """Zero crossings of a sampled smooth signal, refined on its local cubic interpolant.

    Each crossing between samples i and i+1 is the root of the cubic through samples
    i−1..i+2 (fourth-order accurate for a smooth signal), found by the bracketing root finder
    to 1e-13 max(1, |t|).

    Returns
    -------
    times, falling : ndarray
        Crossing times and True where ``f`` goes from positive to negative.
    """
    t, f = np.asarray(t, dtype=float), np.asarray(f, dtype=float)
    pos = f >= 0
    i = np.nonzero(pos[:-1] != pos[1:])[0]
    if i.size == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    lo = np.clip(i - 1, 0, max(t.size - 4, 0))
    idx = lo[:, None] + np.arange(min(4, t.size))[None, :]
    tt, ff = t[idx], f[idx]

    def fun(x, k):
        # Lagrange form of the cubic through (tt[k], ff[k])
        out = np.zeros_like(x)
        for a in range(tt.shape[1]):
            w = np.ones_like(x)
            for b in range(tt.shape[1]):
                if a != b:
                    w *= (x - tt[k, b]) / (tt[k, a] - tt[k, b])
            out += ff[k, a] * w
        return out

    root, _ = refine_brackets(fun, t[i], t[i + 1], f[i], f[i + 1],
                              xtol=1e-13 * max(1.0, float(np.max(np.abs(t)))))
    return root, pos[i]
