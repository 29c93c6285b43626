r"""Profile-likelihood 95 % intervals: where the re-fitted cost rises by the F/χ² threshold.

Why. The linearised interval :math:`\hat u_i \pm t\,\mathrm{se}_i` assumes the residual is linear
in the parameters over the interval; the profile interval follows the cost itself, does not
depend on how the parameter is scaled, and says when the data do not bound a parameter (open
ends). On records like the recovery study's (two revolutions, 1–10 % noise) the cost is
quadratic over the interval and both intervals agree (reports/estimation/profile_check.md).
The profile matters where the data are weak (short records, high noise, estimates near a
bound) or where the cost has a cliff (a contact event appearing) inside the linearised interval.

Definition. With the weighted residual :math:`r(u)` of :class:`~xh_dae.estimation.problem.Problem`
re-scaled per channel by the residual variances :math:`s_c^2` of the fit
(:func:`~xh_dae.estimation.result.covariance`: :math:`\tilde r = r / s_c` on channel *c*, so that
:math:`\sum \tilde r^2 = n - p` at the optimum), the profile of parameter *i* is

.. math::

    P_i(v) = \min_{u:\,u_i = v} \sum_k \tilde r_k(u)^2,

the other parameters — the nuisance phase and biases included — re-fitted with :math:`u_i`
held. The 95 % interval is :math:`\{v: P_i(v) - P_i(\hat u_i) \le q\}` with
:math:`q = F_{1,\,n-p;\,0.95} = t_{0.975,\,n-p}^2`, i.e. the cost :math:`\sum r^2` rises by
:math:`q\,s^2`. :math:`q \to \chi^2_{1;0.95} = 3.841` for large *n* (3.843 for the 4 840
residuals of two revolutions of two channels at 10 kHz); the *F* form is the exact interval of
a model linear in its parameters with Gaussian noise of unknown variance, where the profile
interval *is* the linearised *t* interval — the check of :func:`profile_intervals` in
tests/test_estimation_profile.py. The interval is invariant under the transformation of the
parameter (log or linear scaling give the same physical interval); the linearised one is not.

Algorithm (per parameter and side).

* Signed root. :math:`h(v) = \sqrt{\max(P_i(v) - P_i(\hat u_i), 0)}` is linear in *v* for a
  linear model, :math:`h = |v - \hat u_i| / \mathrm{se}_i`; the end is :math:`h(v) = t`.
* Bracket from the linearised end :math:`v_1 = \hat u_i \pm t\,\mathrm{se}_i` (clipped to the
  bounds): secant steps on *h* through the inside points (extrapolation at most ``max_expand``
  times the distance to the estimate), then regula falsi (Illinois) once the end is bracketed,
  bisection next to a failed simulation or a point far outside (:math:`h > 2t`) or after three
  steps that kept the same end; stop when
  :math:`|h - t| \le` ``tol`` · *t* (the end to about ``tol`` of the half-width) or when the
  bracket is narrower than 2 ``tol`` times its distance from the estimate (a profile with a
  cliff — a contact event appearing between two profile points — never satisfies the first
  test). Typically one to three profile points per end. :func:`next_trial` is this rule, a pure
  function of the side's points; :class:`ProfileWalk` walks a side, :class:`ProfileRun` holds
  what the profiles share (the minimum, the re-base).
* Open ends. If the cost stays below the threshold up to a bound of the search box, the end is
  the bound and is marked *open* (the data do not bound the parameter on that side). An end not
  reached within ``max_points`` profile points while every point stayed below the threshold (a
  profile that flattens out) is the farthest point, marked open and not converged; one that
  was bracketed but not resolved is interpolated inside the bracket and marked not converged.
* Re-fits. Each profile point minimises over the free coordinates by Levenberg–Marquardt with a
  Broyden-updated Jacobian (:func:`~xh_dae.estimation.numerics.broyden_lm`), started from the
  exact (IDAS-sensitivity) Jacobian of the fit's optimum, carried from point to point. The starting point is the linear
  extrapolation of the free coordinates through the two nearest profile points on the same
  side, or, for the first point of a side, the linearised conditional optimum
  :math:`\hat u_{-i} + \Sigma_{-i,i}/\Sigma_{ii}\,(v - \hat u_i)` (:math:`\Sigma` the
  covariance). One simulation per iteration; when a step is rejected the Jacobian is
  recomputed once at the current point (``jac``, forward differences in the optimiser: one
  simulation per free physical parameter) — without that, a Jacobian carried from the optimum
  stalls the re-fit in a strongly curved model, above the profile's true value (an interval
  too narrow). The re-fit stops when the decrease of :math:`\sum\tilde r^2` — predicted by
  the Gauss–Newton model, or achieved by a step the model agreed with — is below ``inner_tol``
  (1e-2 against the threshold 3.84: the end moves by about ``inner_tol``/(2q) ≈ 0.1 % of the
  half-width; the LM's cost is ½ Σ r̃², so its tolerance is ``inner_tol``/2) or after
  ``inner_max_evaluations`` evaluations. A re-fit stopped by that cap may lie above the
  conditional minimum — along a flat, curved valley of the nuisances far above it — and so put
  the end too close to the estimate: an end whose bounding point (the nearest at or beyond the
  threshold) is such a re-fit is marked ``capped`` and the interval is not trusted (below).
* Centre. With ``recentre`` the fit's optimum is first re-minimised over all coordinates the
  same way (the fit stops at ``xtol``/``ftol``, and the profile's simulations may use a
  tighter tolerance than the fit's, ``rtol``: the minimum moves slightly).
* Solver tolerance (DAE fits, :class:`~xh_dae.estimation.optimiser.Optimiser`): the profile's
  simulations run at ``rtol`` (1e-10; the fit's 1e-8 otherwise): at the fit's tolerance the cost
  :math:`\sum r^2` along d at the scale of the interval carries IDAS noise of 0.1–0.5, which
  against the threshold 3.84 moves the ends by a few per cent and makes the re-fits stall; a
  simulation at 1e-10 costs 1.3–1.5 times one at 1e-8, and the smoother cost needs fewer of
  them (reports/estimation/discussion.md).
* The profile is local: it follows the branch of conditional minima connected to the optimum.
  A separate, deeper basin of the nuisance parameters at some held value is not searched for
  (a global profile would need a multistart per point).
* A profile below the optimum (:math:`P_i(v) < P_i(\hat u_i)` by more than ``inner_tol``: the
  fit stopped short of the minimum) re-bases the minimum and is reported. The ends found before
  are then relative to the old minimum, so :meth:`ProfileInterval.issues` rejects all the
  intervals when the profiles went below the centre by more than ``rebase_limit`` (0.25: the
  ends would be off by about 0.25/(2q) ≈ 3 % of the half-width), and an interval with an
  unresolved (bracketed but not converged) or capped end or one that misses the estimate; the optimiser
  then reports the linearised interval with the reason. The profiles stop as soon as the
  decrease exceeds ``rebase_limit``, and the lowest re-fitted point (all coordinates) is
  returned as :attr:`ProfileInterval.lowest_u`: the optimiser continues its fit from there
  and profiles again (``OptimiserOptions.max_restarts``).

Cost: typically 10–15 simulations for three parameters and the phase (two revolutions, rtol
1e-10), a small part of the fit; a profile with a cliff or a rejected one takes up to about
100 (reports/estimation/discussion.md).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import stats

from ..errors import UsageError
from .numerics import broyden_lm, forward_jacobian

log = logging.getLogger(__name__)

CI_METHODS = ("sandwich", "linear", "profile")


@dataclass
class ProfileOptions:
    """Settings of :func:`profile_intervals` (module doc).

    Attributes
    ----------
    level : float
        Confidence level (0.95).
    tol : float
        An end is accepted when the signed root is within ``tol`` · t of t (≈ ``tol`` of the
        half-width).
    max_points, max_expand : int, float
        Profile points per end at most; largest outward step, in multiples of the distance
        from the estimate.
    inner_max_evaluations, inner_tol : int, float
        Evaluations per re-fit at most; predicted decrease of Σ r̃² below which a re-fit stops.
    fd_step : float
        Forward-difference step (× max(1, |u|)) of the Jacobian refresh when no ``jac`` is given.
    recentre : bool
        Re-minimise the fit's optimum first.
    rebase_limit : float
        Largest decrease of Σ r̃² below the centre found by the profiles before the intervals are
        rejected (:meth:`ProfileInterval.issues`).
    rtol : float or None
        IDAS relative tolerance of the profile's simulations (DAE fits; None: the fit's).
    """

    level: float = 0.95
    tol: float = 0.01
    max_points: int = 12
    max_expand: float = 4.0
    inner_max_evaluations: int = 10
    inner_tol: float = 1e-2
    fd_step: float = 1e-4
    recentre: bool = True
    rebase_limit: float = 0.25
    rtol: float | None = 1e-10

    def validate(self) -> None:
        if not 0.5 < self.level < 1:
            raise UsageError(f"profile level {self.level} must be in (0.5, 1)", "e.g. 0.95")
        if (not 0 < self.tol < 0.5 or self.max_points < 2 or self.inner_max_evaluations < 2
                or not 0 < self.fd_step < 0.1 or not self.inner_tol > 0
                or (self.rtol is not None and not 0 < self.rtol < 1)):
            raise UsageError("profile tolerances out of range",
                             "tol in (0, 0.5), max_points >= 2, inner_max_evaluations >= 2, fd_step in (0, 0.1)")


@dataclass
class ProfileEnd:
    """One end of a profile interval (in the optimiser coordinate ``u``)."""

    u: float
    open: bool
    converged: bool
    points: list = field(default_factory=list)  # [(u_i, delta)] of the profile points, in order
    capped: bool = False  # the re-fit that put the end here stopped at its evaluation cap


@dataclass
class ProfileInterval:
    """The profile interval of one parameter (coordinate ``u``) and how it was found."""

    index: int
    lower: ProfileEnd
    upper: ProfileEnd
    evaluations: int
    wall_s: float
    rebased: float = 0.0  # how far this profile went below the minimum so far (Σ r̃² units), if it did
    centre: float = float("nan")  # the profile's minimum (u), after ``recentre``
    centre_shift: float = 0.0  # centre − the fit's optimum (u)
    centre_drop: float = 0.0  # Σ r̃² at the fit's optimum − at the centre (``recentre``)
    rebased_total: float = 0.0  # how far all the profiles together went below the centre
    lowest_u: np.ndarray | None = None  # the lowest re-fitted point of all the profiles (full u), if below the centre

    def issues(self, estimate_u: float, rebase_limit: float) -> list[str]:
        """Why the interval cannot be trusted (empty if it can).

        Parameters
        ----------
        estimate_u
            The fit's estimate of this coordinate.
        rebase_limit
            Largest tolerated decrease of Σ r̃² below the centre found by the profiles
            (:attr:`ProfileOptions.rebase_limit`).
        """
        out = []
        if self.rebased_total > rebase_limit:
            out.append(f"the profiles found a sum of squares {self.rebased_total:.3g} below the fit's optimum "
                       f"(> {rebase_limit:g}): the fit stopped short of a minimum")
        for end, side in ((self.lower, "lower"), (self.upper, "upper")):
            if not end.converged and not end.open:
                out.append(f"its {side} end was not resolved")
            elif end.capped:
                out.append(f"its {side} end rests on a re-fit stopped by its evaluation cap (the profile may lie "
                           "above its minimum there: an interval too narrow)")
        if not self.lower.u <= estimate_u <= self.upper.u:
            out.append("it does not contain the estimate")
        return out

    @property
    def u_interval(self) -> tuple[float, float]:
        return self.lower.u, self.upper.u

    def to_dict(self) -> dict:
        return {"u": [self.lower.u, self.upper.u], "open": [self.lower.open, self.upper.open],
                "converged": [self.lower.converged, self.upper.converged],
                "capped": [self.lower.capped, self.upper.capped],
                "profile_points_u_delta": {"lower": self.lower.points, "upper": self.upper.points},
                "evaluations": self.evaluations, "wall_s": self.wall_s,
                "below_fit_minimum_by": self.rebased, "centre_u": self.centre, "centre_shift_u": self.centre_shift,
                "centre_drop": self.centre_drop, "below_centre_total": self.rebased_total}


def threshold(dof: int, level: float = 0.95) -> float:
    """The profile threshold :math:`q = F_{1,\\mathrm{dof}}(level) = t^2` (module doc)."""
    return float(stats.f.ppf(level, 1, max(int(dof), 1)))


class SignedRoot(NamedTuple):
    """A profile point as the trial-value rule sees it: held value ``v`` and signed root ``h`` (module doc)."""

    v: float
    h: float


@dataclass
class Trial:
    """What :func:`next_trial` decided: the next held value ``v``, or the ``end`` of the side."""

    v: float | None = None
    end: ProfileEnd | None = None
    illinois: int = 0  # > 0: the outside end was kept that many times in a row, < 0: the inside end


def _interpolate(a: SignedRoot, b: SignedRoot, t: float) -> float:
    """Where the chord through ``a`` and ``b`` reaches ``t`` (the midpoint if it cannot)."""
    if math.isfinite(b.h) and b.h != a.h:
        return a.v + (t - a.h) * (b.v - a.v) / (b.h - a.h)
    return 0.5 * (a.v + b.v)


def next_trial(side: Sequence[SignedRoot], centre: SignedRoot, estimate: float, direction: float, t: float,
               last_h: float, lo: float, hi: float, illinois: int, tol: float, max_expand: float) -> Trial:
    r"""The next held value of one side of a profile, or its end (module doc, "Algorithm").

    Parameters
    ----------
    side
        The side's points so far, the centre included (:math:`(v - \hat u_i)\,` ``direction`` ≥ 0).
    centre
        The estimate's point (the second point of the first secant).
    estimate, direction
        :math:`\hat u_i` and the side (−1 lower, +1 upper).
    t
        The signed root's target :math:`\sqrt q`.
    last_h
        Signed root of the newest point.
    lo, hi
        Bounds of the coordinate.
    illinois
        The Illinois counter so far (:attr:`Trial.illinois`).
    tol, max_expand
        :attr:`ProfileOptions.tol`, :attr:`ProfileOptions.max_expand`.

    Returns
    -------
    Trial
        ``end`` set when the side is finished (bracketed to ``2 tol`` of its distance, or the
        estimate itself outside after a re-base), else the next ``v``.
    """
    dist = lambda pt: abs(pt.v - estimate)  # noqa: E731
    inside = [pt for pt in side if pt.h < t]
    outside = [pt for pt in side if pt.h >= t]
    if not inside:  # re-based so far that even the estimate is outside: no interval (issues())
        return Trial(end=ProfileEnd(side[-1].v, False, False), illinois=illinois)
    a = max(inside, key=dist)  # farthest inside
    if not outside:  # secant through the two farthest inside points, expansion limited
        b = sorted(inside, key=dist)[-2] if len(inside) > 1 else centre
        slope = (a.h - b.h) / (a.v - b.v) if a.v != b.v else 0.0
        limit = estimate + max_expand * (a.v - estimate)
        cand = a.v + (t - a.h) / slope if slope * direction > 0 else limit
        if abs(cand - estimate) > abs(limit - estimate):
            cand = limit
        return Trial(v=float(np.clip(cand, lo, hi)), illinois=illinois)
    b = min(outside, key=dist)  # nearest outside
    illinois = (max(illinois, 0) + 1) if last_h >= t else (min(illinois, 0) - 1)
    if abs(b.v - a.v) <= 2 * tol * dist(b):
        # bracketed to 2 tol of its distance: the end is known to tol (a cliff in the profile,
        # e.g. a contact event appearing, never gives |h - t| <= tol t)
        return Trial(end=ProfileEnd(float(_interpolate(a, b, t)), False, True), illinois=illinois)
    if not b.h <= 2 * t or abs(illinois) >= 3:  # bisection: far outside or failed, or slow progress
        return Trial(v=0.5 * (a.v + b.v), illinois=illinois)
    fa, fb = a.h - t, b.h - t
    if illinois >= 2:  # the inside end stayed twice: halve its weight ... and vice versa
        fa *= 0.5 ** (illinois - 1)
    elif illinois <= -2:
        fb *= 0.5 ** (-illinois - 1)
    cand = b.v - fb * (b.v - a.v) / (fb - fa) if fb != fa else 0.5 * (a.v + b.v)
    lo_ab, hi_ab = min(a.v, b.v), max(a.v, b.v)
    w = hi_ab - lo_ab
    return Trial(v=float(np.clip(cand, lo_ab + 0.02 * w, hi_ab - 0.02 * w)), illinois=illinois)


def unresolved_end(side: Sequence[SignedRoot], centre: SignedRoot, estimate: float, t: float) -> ProfileEnd:
    """The end of a side not resolved within ``max_points``: interpolated inside the bracket, or
    the farthest point (open) if the threshold was never reached; not converged (module doc)."""
    dist = lambda pt: abs(pt.v - estimate)  # noqa: E731
    inside = [pt for pt in [centre, *side] if pt.h < t] or [centre]
    outside = [pt for pt in side if pt.h >= t]
    a = max(inside, key=dist)
    if outside:
        b = min(outside, key=dist)
        v_end = _interpolate(a, b, t)
    else:  # never reached the threshold: the end lies beyond the farthest point, open
        v_end = a.v
    return ProfileEnd(float(v_end), not outside, False)


@dataclass
class ProfilePoint:
    """A re-fitted profile point: held value ``v``, Σ r̃² of the re-fit (inf if it failed), free
    coordinates ``x``."""

    v: float
    ssq: float
    x: np.ndarray
    converged: bool = True  # the re-fit met its stop rule (not the evaluation cap)


class ProfileRun:
    """The profiles of one fit: the scaled residual, the covariance, and the minimum all profiles share.

    Holds the state the profiles of different parameters share — the lowest Σ r̃² found so far
    (:attr:`base`), how far the profiles went below the fit's optimum (:attr:`rebased`) and the
    lowest re-fitted point (:attr:`lowest`); :meth:`interval` walks one parameter's profile
    (:class:`ProfileWalk`). Arguments as :func:`profile_intervals`.
    """

    def __init__(self, fun, u_hat, J, blocks, s2, lo, hi, options: ProfileOptions, jac=None, jac_cost=None):
        self.o = options
        self.fun = fun
        self.u_fit = np.asarray(u_hat, dtype=float).copy()
        self.u_hat = self.u_fit.copy()
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.n, self.p = J.shape
        self.scale = np.ones(self.n)
        for b, v in zip(blocks, s2):
            self.scale[b] = 1.0 / math.sqrt(v) if v > 0 else 1.0
        self.jac, self.jac_cost = jac, jac_cost
        self.Jt = J * self.scale[:, None]
        A = self.Jt.T @ self.Jt
        try:
            self.cov = np.linalg.inv(A)
        except np.linalg.LinAlgError:
            self.cov = np.linalg.pinv(A)
        r0, _ = self.f(self.u_hat)
        self.base = float(r0 @ r0)  # the minimum of Σ r̃² so far
        self.rebased = 0.0  # how far the profiles went below the fit's optimum
        self.lowest: np.ndarray | None = None
        self.centre_drop = 0.0
        self.t = math.sqrt(threshold(self.n - self.p, self.o.level))

    def f(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """The re-scaled residual r̃ at ``u`` and whether it could be evaluated."""
        r, ok = self.fun(u)
        return np.asarray(r, dtype=float) * self.scale, ok

    def refit(self, full: Callable[[np.ndarray], np.ndarray], cols: list[int], x0: np.ndarray,
              J0: np.ndarray):
        """Minimise Σ r̃² over the coordinates ``cols`` of ``u = full(x)`` from ``x0``
        (:func:`~xh_dae.estimation.numerics.broyden_lm`, ``J0`` carried); the Jacobian refresh
        is ``jac`` or forward differences."""
        g = lambda x: self.f(full(x))  # noqa: E731
        if self.jac is not None:
            def refresh(x, fx):
                return (np.asarray(self.jac(full(x)), dtype=float) * self.scale[:, None])[:, cols]
            cost = len(cols) if self.jac_cost is None else int(self.jac_cost)
        else:
            def refresh(x, fx):
                return forward_jacobian(g, x, fx, self.o.fd_step, self.hi[cols])
            cost = len(cols)
        return broyden_lm(g, x0, self.lo[cols], self.hi[cols], max_nfev=self.o.inner_max_evaluations, J0=J0,
                          jacobian=refresh, jacobian_cost=cost, atol=0.5 * self.o.inner_tol)

    def recentre(self) -> None:
        """Re-minimise the fit's optimum over all coordinates (``recentre``; module doc)."""
        res = self.refit(lambda x: x, list(range(self.p)), self.u_hat, self.Jt)
        ssq = 2 * res.cost
        if res.ok and ssq < self.base:
            se = np.sqrt(np.maximum(np.diag(self.cov), 1e-300))
            log.info("profile centre: sum of squares %.4g lower %.3g standard errors from the fit's optimum "
                     "(%d evaluations)", self.base - ssq, float(np.max(np.abs(res.x - self.u_hat) / se)),
                     res.evaluations)
            self.u_hat, self.centre_drop, self.base = res.x, self.base - ssq, ssq

    def h(self, ssq: float) -> float:
        """Signed root :math:`\\sqrt{\\max(P - P_{min}, 0)}` of a profile value (inf if it failed)."""
        return math.sqrt(max(ssq - self.base, 0.0)) if math.isfinite(ssq) else math.inf

    def note(self, ssq: float, u: np.ndarray, i: int, v: float) -> None:
        """Re-base the minimum if the re-fit at ``u`` (coordinate ``i`` held at ``v``) went below it."""
        if ssq < self.base - self.o.inner_tol:
            log.info("profile of coordinate %d: sum of squares %.4g below the fit's minimum at u = %.6g; "
                     "re-based", i, self.base - ssq, v)
            self.rebased += self.base - ssq
            self.base = ssq
            self.lowest = u.copy()  # a restart point for the optimiser (module doc)

    @property
    def stopped(self) -> bool:
        """The profiles went below the optimum by more than ``rebase_limit``: the intervals are rejected anyway."""
        return self.rebased > self.o.rebase_limit

    def interval(self, i: int) -> ProfileInterval:
        """The profile interval of coordinate ``i``."""
        wall = time.perf_counter()
        centre = float(self.u_hat[i])
        shift = float(self.u_hat[i] - self.u_fit[i])
        if self.stopped:
            return ProfileInterval(i, ProfileEnd(centre, False, False), ProfileEnd(centre, False, False), 0, 0.0,
                                   0.0, centre, shift)
        rebased_before = self.rebased
        walk = ProfileWalk(self, i)
        lower, upper = walk.side(-1.0), walk.side(1.0)
        return ProfileInterval(i, lower, upper, walk.evaluations, time.perf_counter() - wall,
                               self.rebased - rebased_before, centre, shift)


class ProfileWalk:
    """The profile of one coordinate ``i``: its re-fitted points and the walk along each side (module doc)."""

    def __init__(self, run: ProfileRun, i: int):
        self.run = run
        self.i = i
        self.estimate = float(run.u_hat[i])
        self.free = [j for j in range(run.p) if j != i]
        cov = run.cov
        self.se = math.sqrt(max(cov[i, i], 0.0))
        # the linearised conditional optimum of the free coordinates per unit of u_i (module doc)
        self.path = cov[self.free, i] / cov[i, i] if cov[i, i] > 0 else np.zeros(len(self.free))
        self.points = [ProfilePoint(self.estimate, run.base, run.u_hat[self.free].copy())]
        self.evaluations = 0

    def _on_side(self, pt: ProfilePoint, v: float) -> bool:
        return (pt.v - self.estimate) * (v - self.estimate) >= 0

    def start(self, v: float) -> np.ndarray:
        """Start of the re-fit at ``v``: the free coordinates extrapolated through the two nearest
        resolved points on ``v``'s side, or along the linearised path from the nearest (module doc)."""
        near = sorted((pt for pt in self.points if math.isfinite(pt.ssq) and self._on_side(pt, v)),
                      key=lambda pt: abs(pt.v - v))
        a = near[0]
        if len(near) > 1 and near[1].v != a.v:
            b = near[1]
            return a.x + (a.x - b.x) * ((v - a.v) / (a.v - b.v))
        return a.x + self.path * (v - a.v)

    def full(self, v: float, x: np.ndarray) -> np.ndarray:
        u = self.run.u_hat.copy()
        u[self.i] = v
        u[self.free] = x
        return u

    def profile_at(self, v: float, Jf: np.ndarray) -> tuple[ProfilePoint, np.ndarray]:
        """Re-fit the free coordinates with ``u_i = v``; the point and the updated Jacobian."""
        res = self.run.refit(lambda x: self.full(v, x), self.free, self.start(v), Jf)
        self.evaluations += res.evaluations
        if not res.ok:
            return ProfilePoint(v, math.inf, res.x), res.jac
        ssq = 2 * res.cost
        self.run.note(ssq, self.full(v, res.x), self.i, v)
        return ProfilePoint(v, ssq, res.x, res.converged), res.jac

    def _roots(self, pts) -> list[SignedRoot]:
        return [SignedRoot(pt.v, self.run.h(pt.ssq)) for pt in pts]

    def side(self, direction: float) -> ProfileEnd:
        """Walk one side (−1 lower, +1 upper) to its end (module doc)."""
        run, o, i = self.run, self.run.o, self.i
        t = run.t
        bound = float(run.lo[i] if direction < 0 else run.hi[i])
        Jf = run.Jt[:, self.free].copy()
        first = len(self.points)
        v = float(np.clip(self.estimate + direction * t * self.se, run.lo[i], run.hi[i])) if self.se > 0 else bound
        end = None if not run.stopped else ProfileEnd(self.estimate, False, False)
        illinois = 0
        for _ in range(o.max_points if end is None else 0):
            if v == self.estimate:  # the estimate is at this bound
                end = ProfileEnd(v, True, True)
                break
            pt, Jf = self.profile_at(v, Jf)
            self.points.append(pt)
            if run.stopped:
                log.warning("the profile went %.3g below the fit's optimum (more than rebase_limit %g): "
                            "the fit stopped short of a minimum; profiles stopped", run.rebased, o.rebase_limit)
                end = ProfileEnd(v, False, False)
                break
            h = run.h(pt.ssq)
            if abs(h - t) <= o.tol * t:
                end = ProfileEnd(v, False, True)
                break
            if h < t and v == bound:
                end = ProfileEnd(v, True, True)
                break
            side = self._roots(p for p in self.points if self._on_side(p, self.estimate + direction))
            trial = next_trial(side, self._roots(self.points[:1])[0], self.estimate, direction, t, h,
                               float(run.lo[i]), float(run.hi[i]), illinois, o.tol, o.max_expand)
            illinois = trial.illinois
            if trial.end is not None:
                end = trial.end
                break
            v = trial.v
        mine = self.points[first:]
        if end is None:
            end = unresolved_end(self._roots(mine), self._roots(self.points[:1])[0], self.estimate, t)
            log.warning("profile of coordinate %d did not resolve its %s end in %d points", i,
                        "lower" if direction < 0 else "upper", o.max_points)
        end.points = [(float(pt.v), float(pt.ssq - run.base)) for pt in mine]
        if not end.open:  # the point that bounds the end: the nearest at or beyond the threshold
            beyond = [pt for pt in mine if run.h(pt.ssq) >= (1.0 - o.tol) * t and math.isfinite(pt.ssq)]
            if beyond:
                end.capped = not min(beyond, key=lambda pt: abs(pt.v - self.estimate)).converged
        return end


def profile_intervals(fun: Callable[[np.ndarray], tuple[np.ndarray, bool]], u_hat: np.ndarray,
                      J: np.ndarray, blocks: Sequence[slice], s2: Sequence[float], indices: Sequence[int],
                      lo: np.ndarray, hi: np.ndarray, options: ProfileOptions | None = None,
                      progress: Callable[[int, int], None] | None = None,
                      jac: Callable[[np.ndarray], np.ndarray] | None = None,
                      jac_cost: int | None = None) -> dict[int, ProfileInterval]:
    """Profile-likelihood intervals of the coordinates ``indices`` (module doc).

    Parameters
    ----------
    fun
        ``u -> (r, ok)``: the weighted residual of the fit (before the per-channel re-scaling)
        and whether the model could be evaluated.
    u_hat
        The fit's optimum.
    J
        ∂r/∂u at ``u_hat`` (n × p), e.g. the covariance's sensitivity Jacobian.
    blocks, s2
        Residual rows of each channel and its residual variance (the covariance's).
    indices
        Coordinates to profile.
    lo, hi
        Bounds of ``u`` (±inf for unbounded coordinates).
    options
        :class:`ProfileOptions`.
    progress
        ``(done, total)`` after each parameter.
    jac, jac_cost
        ``u -> ∂r/∂u`` (n × p) used to refresh a stale Broyden Jacobian of a re-fit
        (:func:`~xh_dae.estimation.numerics.broyden_lm`) and what one call costs in evaluations
        of ``fun``; default forward differences of ``fun`` in the free coordinates
        (:func:`~xh_dae.estimation.numerics.forward_jacobian`, step ``fd_step``), costing one
        evaluation per free coordinate.

    Returns
    -------
    dict
        index -> :class:`ProfileInterval`.
    """
    o = options or ProfileOptions()
    o.validate()
    run = ProfileRun(fun, u_hat, J, blocks, s2, lo, hi, o, jac, jac_cost)
    if o.recentre:  # the minimum of the profile's own residual (e.g. at a tighter solver tolerance)
        run.recentre()
    out: dict[int, ProfileInterval] = {}
    for count, i in enumerate(indices):
        out[i] = run.interval(i)
        if progress is not None:
            progress(count + 1, len(indices))
    for pr in out.values():
        pr.centre_drop = run.centre_drop
        pr.rebased_total = run.rebased
        pr.lowest_u = run.lowest
    return out
