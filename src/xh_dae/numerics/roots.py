"""Vectorised bracketing root finding: many independent brackets refined at once.

Used for jump angles (sign changes of F_n), branch births/deaths, rod-load reversals and the
sign changes of sampled signals. The method is the Illinois variant of regula falsi with a
bisection safeguard: every iterate stays inside its bracket, so a root found is a root of the
function, never a grid point, and the bracket shrinks to the requested width.
"""

from __future__ import annotations

import numpy as np


def refine_brackets(fun, a, b, fa=None, fb=None, xtol: float = 1e-10, max_iter: int = 200):
    """Refine brackets ``[a, b]`` with ``fun(a) * fun(b) <= 0`` to width ``xtol``.

    Parameters
    ----------
    fun
        Vectorised function ``fun(x, idx) -> f`` evaluating bracket ``idx`` (an integer index
        array into the original brackets) at points ``x``.
    a, b
        Bracket ends (1-D arrays of equal length).
    fa, fb
        ``fun`` at ``a`` and ``b`` if already known.
    xtol
        Final bracket width.

    Returns
    -------
    root, froot : ndarray
        The root estimate of each bracket (the end with the smaller |f| once the bracket is
        narrower than ``xtol``) and the function value there.

    Raises
    ------
    ValueError
        If a bracket does not bracket a sign change.
    """
    a = np.array(a, dtype=float)
    b = np.array(b, dtype=float)
    n = a.size
    idx_all = np.arange(n)
    fa = fun(a, idx_all) if fa is None else np.array(fa, dtype=float)
    fb = fun(b, idx_all) if fb is None else np.array(fb, dtype=float)
    if np.any(fa * fb > 0):
        raise ValueError("refine_brackets: some brackets do not contain a sign change")
    fa_s, fb_s = fa.copy(), fb.copy()  # Illinois-scaled copies used for the secant only
    last = np.zeros(n, dtype=int)  # +1: a was replaced last time, -1: b was
    active = (np.abs(b - a) > xtol) & (fa != 0) & (fb != 0)
    for it in range(max_iter):
        if not active.any():
            break
        i = np.nonzero(active)[0]
        ai, bi = a[i], b[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = (ai * fb_s[i] - bi * fa_s[i]) / (fb_s[i] - fa_s[i])
        lo, hi = np.minimum(ai, bi), np.maximum(ai, bi)
        bad = ~np.isfinite(c) | (c <= lo) | (c >= hi) | (it % 4 == 3)  # bisect every 4th step
        c = np.where(bad, 0.5 * (ai + bi), c)
        fc = fun(c, i)
        repl_a = np.sign(fc) == np.sign(fa[i])
        ia, ib = i[repl_a], i[~repl_a]
        # Illinois: the end kept for the second time in a row has its value halved
        fb_s[ia[last[ia] == 1]] *= 0.5
        fa_s[ib[last[ib] == -1]] *= 0.5
        a[ia], fa[ia], fa_s[ia], last[ia] = c[repl_a], fc[repl_a], fc[repl_a], 1
        b[ib], fb[ib], fb_s[ib], last[ib] = c[~repl_a], fc[~repl_a], fc[~repl_a], -1
        done = (np.abs(b[i] - a[i]) <= xtol) | (fc == 0)
        active[i[done]] = False
    root = np.where(np.abs(fa) <= np.abs(fb), a, b)
    froot = np.where(np.abs(fa) <= np.abs(fb), fa, fb)
    return root, froot
