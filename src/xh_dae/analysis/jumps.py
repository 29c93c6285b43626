"""Jump angles: the crank angles where the guide normal force F_n changes sign.

Where F_n (paper Eq 13) changes sign the crosshead is pushed from one guide to the other — the
paper's jump points A, B, C, D. They are found for one or many values of a parameter at once:

1. F_n is evaluated on a periodic grid of crank angles for all parameter values together
   (NumPy broadcasting, no Python loops);
2. every sign change between neighbouring grid points gives a bracket; every local extremum
   of F_n that approaches zero within a grid cell is located by golden-section search, and if
   F_n changes sign there the cell holds two roots (two jumps about to merge), bracketed on
   either side of the extremum — so close pairs of roots are not lost between grid points;
3. each bracket is refined by the Illinois bracketing method to ``xtol`` (default 1e-11 rad),
   so a reported angle is a root of F_n, never a grid point;
4. the sensitivity dθ_j/dk to the parameter k follows from the implicit-function theorem on
   F_n(θ, k) = 0::

       dθ_j/dk = −(∂F_n/∂k) / (∂F_n/∂θ)      at θ = θ_j,

   with both partial derivatives from CasADi's automatic differentiation of the very same
   physics code (:mod:`xh_dae.backend`).

Direction: ``+1`` where F_n goes from positive to negative with growing θ (the crosshead
leaves the lower guide for the upper one: an *up-jump*), ``−1`` for a down-jump.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..physics.forces import guide_normal_force
from ..numerics.roots import refine_brackets

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass
class JumpAngles:
    """Jump angles for a list of values of one parameter, as flat arrays (one row per jump).

    Attributes
    ----------
    param
        Name of the varied parameter (``"subsidence"`` by default).
    values
        The K parameter values, in the parameter's SI unit.
    index
        For each jump, the index into ``values`` it belongs to.
    theta
        Jump angle [rad] in [0, 2π), sorted within each value.
    direction
        +1 up-jump (F_n from + to −), −1 down-jump.
    F_n
        Residual F_n at the reported angle [N].
    dtheta_dk
        dθ/dk by the implicit-function theorem [rad per unit of ``param``].
    dFn_dtheta
        ∂F_n/∂θ at the root [N/rad] (small near a fold where two jumps merge).
    """

    param: str
    values: np.ndarray
    index: np.ndarray
    theta: np.ndarray
    direction: np.ndarray
    F_n: np.ndarray
    dtheta_dk: np.ndarray
    dFn_dtheta: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def counts(self) -> np.ndarray:
        """Number of jumps per revolution for each value."""
        return np.bincount(self.index, minlength=len(self.values))

    def angles(self, k: int = 0) -> np.ndarray:
        """Jump angles [rad] of value ``k``."""
        return self.theta[self.index == k]

    def angles_deg(self, k: int = 0) -> np.ndarray:
        """Jump angles [deg] of value ``k``."""
        return np.degrees(self.angles(k))

    def sensitivity(self, k: int = 0) -> np.ndarray:
        """dθ/dk [rad per unit] of the jumps of value ``k``."""
        return self.dtheta_dk[self.index == k]

    def directions(self, k: int = 0) -> np.ndarray:
        """Directions (+1 up, −1 down) of the jumps of value ``k``."""
        return self.direction[self.index == k]


def _broadcast(p, param: str, values: np.ndarray):
    q = dict(p)
    q[param] = values
    return q


def _fn(theta, p, param, values):
    """F_n at element-wise pairs (theta[i], values[i]) — or broadcast shapes."""
    return guide_normal_force(theta, _broadcast(p, param, values))


def _golden_extremum(fun, lo, hi, sign, n_iter: int = 60):
    """Vectorised golden-section search for the minimum of ``sign * fun`` on [lo, hi]."""
    a, b = lo.copy(), hi.copy()
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc, fd = sign * fun(c), sign * fun(d)
    for _ in range(n_iter):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c_new = b - _GOLDEN * (b - a)
        d_new = a + _GOLDEN * (b - a)
        # reuse the surviving interior point
        c, d = np.where(left, c_new, d), np.where(left, c, d_new)
        fc_keep, fd_keep = fc, fd
        fc = np.where(left, sign * fun(c), fd_keep)
        fd = np.where(left, fc_keep, sign * fun(d))
        if np.all(b - a < 1e-12):
            break
    x = 0.5 * (a + b)
    return x, fun(x)


@functools.lru_cache(maxsize=32)
def _partials_function(fixed: tuple, param: str, second: bool = False) -> ca.Function:
    """CasADi function (θ, k) -> (F_n, ∂F_n/∂θ, ∂F_n/∂k[, ∂²F_n/∂θ², ∂²F_n/∂θ∂k])."""
    th = ca.SX.sym("theta")
    k = ca.SX.sym(param)
    p = dict(fixed)
    p[param] = k
    fn = guide_normal_force(th, p)
    f_t, f_k = ca.jacobian(fn, th), ca.jacobian(fn, k)
    outs, names = [fn, f_t, f_k], ["F_n", "dFn_dtheta", "dFn_dk"]
    if second:
        outs += [ca.jacobian(f_t, th), ca.jacobian(f_t, k)]
        names += ["d2Fn_dtheta2", "d2Fn_dtheta_dk"]
    return ca.Function("fn_partials", [th, k], outs, ["theta", param], names)


def fn_partials(theta, p, param: str = "subsidence", values=None, second: bool = False):
    """F_n and its partial derivatives w.r.t. θ and ``param`` by CasADi AD, vectorised.

    Parameters
    ----------
    theta
        Crank angles [rad] (1-D).
    p
        Parameter mapping.
    param
        Parameter k to differentiate with respect to.
    values
        Values of ``param`` for each angle (default ``p[param]``).
    second
        Also return the second partials ∂²F_n/∂θ² and ∂²F_n/∂θ∂k (fold conditions).

    Returns
    -------
    (F_n, ∂F_n/∂θ, ∂F_n/∂k[, ∂²F_n/∂θ², ∂²F_n/∂θ∂k]) as 1-D arrays.
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float)).ravel()
    vals = np.full_like(theta, p[param]) if values is None else \
        np.broadcast_to(np.asarray(values, dtype=float), theta.shape)
    n_out = 5 if second else 3
    if theta.size == 0:
        return tuple(np.zeros(0) for _ in range(n_out))
    fixed = tuple(sorted((k, v) for k, v in dict(p).items() if k != param))
    f = _partials_function(fixed, param, second).map(theta.size)
    out = f(theta[None, :], np.ascontiguousarray(vals)[None, :])
    return tuple(np.asarray(o).ravel() for o in out)


def jump_angles(p, values=None, param: str = "subsidence", grid: int = 720,
                xtol: float = 1e-11, with_sensitivity: bool = True) -> JumpAngles:
    """All sign changes of F_n over one revolution, for one or many values of ``param``.

    Parameters
    ----------
    p
        Parameter set (mapping).
    values
        Values of ``param`` (default: the single value in ``p``).
    param
        Name of the parameter that varies (any numeric parameter).
    grid
        Number of crank-angle grid points per revolution for the bracketing scan.
    xtol
        Width [rad] to which each bracket is refined.
    with_sensitivity
        Also compute dθ/dk by the implicit-function theorem (CasADi AD).

    Returns
    -------
    JumpAngles
    """
    vals = np.atleast_1d(np.asarray(p[param] if values is None else values, dtype=float)).ravel()
    theta = np.linspace(0.0, TWO_PI, grid + 1)
    F = _fn(theta[None, :], p, param, vals[:, None])  # (K, grid+1), periodic: F[:, -1] == F[:, 0]
    pos = F >= 0.0
    # 1) sign changes between neighbours
    kk, ii = np.nonzero(pos[:, :-1] != pos[:, 1:])
    lo_k, lo_a, lo_b = [kk], [theta[ii]], [theta[ii + 1]]
    lo_fa, lo_fb = [F[kk, ii]], [F[kk, ii + 1]]
    # 2) local extrema approaching zero without a sign change: look inside the cells
    Fm, F0, Fp = np.roll(F[:, :-1], 1, axis=1), F[:, :-1], np.roll(F[:, :-1], -1, axis=1)
    same = (pos[:, :-1] == np.roll(pos[:, :-1], 1, axis=1)) & (pos[:, :-1] == np.roll(pos[:, :-1], -1, axis=1))
    s0 = np.where(pos[:, :-1], 1.0, -1.0)
    extremum = same & (s0 * F0 <= s0 * Fm) & (s0 * F0 <= s0 * Fp)
    near = np.abs(F0) < 4.0 * np.maximum(np.abs(Fm - F0), np.abs(Fp - F0))
    ek, ei = np.nonzero(extremum & near)
    if ek.size:
        h = theta[1] - theta[0]
        c_lo, c_hi = theta[ei] - h, theta[ei] + h
        sign = s0[ek, ei]
        xe, fe = _golden_extremum(lambda t: _fn(t, p, param, vals[ek]), c_lo, c_hi, sign)
        split = np.sign(fe) != sign
        if split.any():
            ks, xs, fs = ek[split], xe[split], fe[split]
            f_lo = _fn(c_lo[split], p, param, vals[ks])
            f_hi = _fn(c_hi[split], p, param, vals[ks])
            lo_k += [ks, ks]
            lo_a += [c_lo[split], xs]
            lo_b += [xs, c_hi[split]]
            lo_fa += [f_lo, fs]
            lo_fb += [fs, f_hi]
            log.debug("found %d close pairs of jumps inside grid cells", int(split.sum()))
    k_all = np.concatenate(lo_k)
    a, b = np.concatenate(lo_a), np.concatenate(lo_b)
    fa, fb = np.concatenate(lo_fa), np.concatenate(lo_fb)
    root, froot = refine_brackets(lambda x, i: _fn(x, p, param, vals[k_all[i]]), a, b, fa, fb, xtol=xtol)
    direction = np.where(fa > fb, 1, -1)
    root = np.mod(root, TWO_PI)
    order = np.lexsort((root, k_all))
    k_all, root, froot, direction = k_all[order], root[order], froot[order], direction[order]
    if with_sensitivity:
        _, dfdt, dfdk = fn_partials(root, p, param, vals[k_all])
        with np.errstate(divide="ignore"):
            dtdk = -dfdk / dfdt
    else:
        dfdt = dtdk = np.full(root.shape, np.nan)
    return JumpAngles(param, vals, k_all, root, direction, froot, dtdk, dfdt)
