r"""Profile-likelihood 95 % intervals: where the re-fitted cost rises by the F/χ² threshold.

Why. The linearised interval :math:`\hat u_i \pm t\,\mathrm{se}_i` assumes the residual is linear
in the parameters over the interval; the profile interval follows the cost itself, does not
depend on how the parameter is scaled, and says when the data do not bound a parameter (open
ends). Measured on the impact model (reports/estimation/profile_check.md and summary.md, two
revolutions at 10 kHz, 1–10 % noise): the profile and the linearised 95 % intervals have
widths in the ratio 0.94–1.08 (median 1.000) with centres at most 0.15 half-widths apart, and
the linearised estimator at the truth covers 94.3–95.7 % of 4 000 noise draws on every truth of
the study — on such data the cost is quadratic over the interval, and both intervals are right.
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
  cliff — a contact event appearing between two profile points, seen once in the Monte-Carlo
  check, E·I at truth 10 — never satisfies the first test). Typically one to three profile
  points per end.
* Open ends. If the cost stays below the threshold up to a bound of the search box, the end is
  the bound and is marked *open* (the data do not bound the parameter on that side). An end not
  reached within ``max_points`` profile points while every point stayed below the threshold (a
  profile that flattens out) is the farthest point, marked open and not converged; one that
  was bracketed but not resolved is interpolated inside the bracket and marked not converged.
* Re-fits. Each profile point minimises over the free coordinates by Levenberg–Marquardt with a
  Broyden-updated Jacobian (:func:`broyden_refit`), started from the exact (IDAS-sensitivity)
  Jacobian of the fit's optimum, carried from point to point. The starting point is the linear
  extrapolation of the free coordinates through the two nearest profile points on the same
  side, or, for the first point of a side, the linearised conditional optimum
  :math:`\hat u_{-i} + \Sigma_{-i,i}/\Sigma_{ii}\,(v - \hat u_i)` (:math:`\Sigma` the
  covariance). One simulation per iteration; when a step is rejected the Jacobian is
  recomputed once at the current point (``jac``, forward differences in the optimiser: one
  simulation per free physical parameter) — without that, a Jacobian carried from the optimum
  stalls the re-fit in a strongly curved model, above the profile's true value (an interval
  too narrow). The re-fit stops when the Gauss–Newton model predicts less than ``inner_tol``
  further decrease of :math:`\sum\tilde r^2` (1e-2 against the threshold 3.84: the end moves
  by about ``inner_tol``/(2q) ≈ 0.1 % of the half-width) or after ``inner_max_evaluations``
  evaluations.
* Centre. With ``recentre`` the fit's optimum is first re-minimised over all coordinates the
  same way (the fit stops at ``xtol``/``ftol``, and the profile's simulations may use a
  tighter tolerance than the fit's, ``rtol``: the minimum moves slightly). Over the recovery
  study's 57 profiled fits this lowered Σ r̃² by a median 0 and at most 2.6 (truth 14 at 5 %).
* Solver tolerance (DAE fits, :class:`~xh_dae.estimation.optimiser.Optimiser`): the profile's
  simulations run at ``rtol`` (1e-10; the fit's 1e-8 otherwise). At the fit's tolerance the cost
  :math:`\sum r^2` along d at the scale of the interval carries IDAS noise of 0.1–0.5 (second
  differences of 13 points over ±2 standard errors scattered from −0.02 to 0.73 instead of
  the smooth 0.265 at 1e-10, one revolution at 2 % noise, d = 0.26 mm, 78 kg); against the
  threshold 3.84 that moves the ends by a few per cent and makes the re-fits stall. A
  simulation at 1e-10 costs 1.3–1.5 times one at 1e-8, and the profile then needed 45
  simulations instead of 144 in that case (both with ``inner_tol`` 1e-3; 15 with the default
  1e-2, ends within 0.1 % of the half-width of the 1e-3 ones).
* The profile is local: it follows the branch of conditional minima connected to the optimum.
  A separate, deeper basin of the nuisance parameters at some held value is not searched for
  (a global profile would need a multistart per point).
* A profile below the optimum (:math:`P_i(v) < P_i(\hat u_i)` by more than ``inner_tol``: the
  fit stopped short of the minimum) re-bases the minimum and is reported. The ends found before
  are then relative to the old minimum, so :meth:`ProfileInterval.issues` rejects all the
  intervals when the profiles went below the centre by more than ``rebase_limit`` (0.25: the
  ends would be off by about 0.25/(2q) ≈ 3 % of the half-width), and an interval with an
  unresolved (bracketed but not converged) end or one that misses the estimate; the optimiser
  then reports the linearised interval with the reason. The profiles stop as soon as the
  decrease exceeds ``rebase_limit``, and the lowest re-fitted point (all coordinates) is
  returned as :attr:`ProfileInterval.lowest_u`: the optimiser continues its fit from there
  and profiles again (``OptimiserOptions.max_restarts``). In the recovery study of
  commit 271cc0c this happened once in 60 fits: a local minimum along the d–m3 valley
  (correlation +0.999) with reduced χ² 0.970, where the profile walked 9 units of Σ r̃² down
  the valley.

Cost (recovery study and Monte-Carlo check, two revolutions, three parameters and the phase,
rtol 1e-10): a median of 10–15 simulations, 1.3–1.6 s per fit, on top of a median fit of 4.7 s
started at the truth and 16 s with the search; the worst cases seen took 106 simulations (a
profile with a cliff) and 79 (a rejected profile, stopped at ``rebase_limit``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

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
        from ..errors import UsageError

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
        if not self.lower.u <= estimate_u <= self.upper.u:
            out.append("it does not contain the estimate")
        return out

    @property
    def u_interval(self) -> tuple[float, float]:
        return self.lower.u, self.upper.u

    def to_dict(self) -> dict:
        return {"u": [self.lower.u, self.upper.u], "open": [self.lower.open, self.upper.open],
                "converged": [self.lower.converged, self.upper.converged],
                "profile_points_u_delta": {"lower": self.lower.points, "upper": self.upper.points},
                "evaluations": self.evaluations, "wall_s": self.wall_s,
                "below_fit_minimum_by": self.rebased, "centre_u": self.centre, "centre_shift_u": self.centre_shift,
                "centre_drop": self.centre_drop, "below_centre_total": self.rebased_total}


def threshold(dof: int, level: float = 0.95) -> float:
    """The profile threshold :math:`q = F_{1,\\mathrm{dof}}(level) = t^2` (module doc)."""
    return float(stats.f.ppf(level, 1, max(int(dof), 1)))


def broyden_refit(fun: Callable[[np.ndarray], tuple[np.ndarray, bool]], x0: np.ndarray, J0: np.ndarray,
                  lo: np.ndarray, hi: np.ndarray, max_nfev: int = 10, tol: float = 1e-3,
                  refresh: Callable[[np.ndarray], np.ndarray] | None = None, refresh_cost: int = 0
                  ) -> tuple[np.ndarray, np.ndarray, float, bool, int, np.ndarray]:
    r"""Minimise :math:`\|f(x)\|^2` from ``x0`` with a Broyden-updated Jacobian started at ``J0``.

    Levenberg–Marquardt steps :math:`(J^\mathsf{T}J + \lambda\,\mathrm{diag}J^\mathsf{T}J)\,\delta
    = -J^\mathsf{T}f`, clipped to ``[lo, hi]``; after every trial the rank-one update
    :math:`J \leftarrow J + (\Delta f - J\delta)\delta^\mathsf{T}/\delta^\mathsf{T}\delta`. Stops
    when the Gauss–Newton model predicts a decrease of :math:`\|f\|^2` below ``tol``.

    Parameters
    ----------
    fun
        ``x -> (f, ok)``.
    x0, J0
        Start and the Jacobian to start from (``J0`` may be the Jacobian at another point).
    lo, hi
        Bounds of ``x``.
    max_nfev
        Evaluations of ``fun`` at most (a refresh counts ``refresh_cost``).
    tol
        Stop when the predicted decrease of :math:`\|f\|^2` is below this.
    refresh, refresh_cost
        ``x -> J`` (e.g. finite differences) and what it costs in evaluations. When a step is
        rejected with a Broyden-updated Jacobian, the Jacobian is recomputed by ``refresh`` at
        the current point once (again after the next accepted step): a Jacobian carried from
        far away (a strongly curved model) otherwise stalls the refit above the profile's true
        value — too narrow an interval (tests/test_estimation_profile.py, the curved toy model).

    Returns
    -------
    x, f, ssq, ok, evaluations, J
        The minimiser, its residual and :math:`\|f\|^2`, whether the residual could be
        evaluated there, evaluations used, the updated Jacobian.
    """
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    f, ok = fun(x)
    nfev = 1
    J = np.array(J0, dtype=float, copy=True)
    if x.size == 0 or not ok:
        return x, f, float(f @ f), ok, nfev, J
    ssq = float(f @ f)
    lam = 1e-4
    fresh = False  # J was recomputed by ``refresh`` at the current x (no Broyden update since)

    def renew() -> bool:
        nonlocal J, nfev, fresh, lam
        if refresh is None or fresh or nfev + refresh_cost >= max_nfev:
            return False
        J = np.array(refresh(x), dtype=float, copy=True)
        nfev += refresh_cost
        fresh = True
        return True

    while nfev < max_nfev:
        A = J.T @ J
        g = J.T @ f
        D = np.diag(np.maximum(np.diag(A), 1e-300))
        try:
            dx = np.linalg.solve(A + lam * D, -g)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(J, -f, rcond=None)[0]
        x_new = np.clip(x + dx, lo, hi)
        dx = x_new - x
        pred = ssq - float((f + J @ dx) @ (f + J @ dx))
        if not np.any(dx) or pred < tol:
            break
        f_new, ok_new = fun(x_new)
        nfev += 1
        if not ok_new:
            lam *= 10
            continue
        ssq_new = float(f_new @ f_new)
        if ssq_new < ssq:
            J = J + np.outer(f_new - f - J @ dx, dx) / float(dx @ dx)
            fresh = False
            gain = ssq - ssq_new
            x, f, ssq = x_new, f_new, ssq_new
            lam = max(lam / 10, 1e-8)
            if gain < 0.1 * tol and pred < 10 * tol:
                break
        elif not renew():  # rejected: a fresh Jacobian at x if the carried one is stale, else a shorter step
            J = J + np.outer(f_new - f - J @ dx, dx) / float(dx @ dx)
            lam *= 10
    return x, f, ssq, True, nfev, J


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
        (:func:`broyden_refit`) and what one call costs in evaluations of ``fun``; default
        forward differences of ``fun`` in the free coordinates (step ``fd_step``·max(1, |u|)),
        costing one evaluation per free coordinate.

    Returns
    -------
    dict
        index -> :class:`ProfileInterval`.
    """
    o = options or ProfileOptions()
    o.validate()
    u_hat = np.asarray(u_hat, dtype=float)
    n, p = J.shape
    scale = np.ones(n)
    for b, v in zip(blocks, s2):
        scale[b] = 1.0 / math.sqrt(v) if v > 0 else 1.0

    def f_scaled(u):
        r, ok = fun(u)
        return np.asarray(r, dtype=float) * scale, ok

    Jt = J * scale[:, None]
    A = Jt.T @ Jt
    try:
        cov = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(A)
    def jac_scaled(u, cols):
        return (np.asarray(jac(u), dtype=float) * scale[:, None])[:, cols]

    def refresher(full, cols):
        """``x -> ∂r̃/∂x`` of the coordinates ``cols`` at ``u = full(x)``, and its cost."""
        if jac is not None:
            return (lambda x: jac_scaled(full(x), cols)), (len(cols) if jac_cost is None else int(jac_cost))

        def fd(x):
            f0, _ = f_scaled(full(x))
            out = np.empty((n, len(cols)))
            for k, c in enumerate(cols):
                step = o.fd_step * max(1.0, abs(x[k]))
                if x[k] + step > hi[c]:
                    step = -step
                xk = x.copy()
                xk[k] += step
                fk, _ = f_scaled(full(xk))
                out[:, k] = (fk - f0) / step
            return out
        return fd, len(cols) + 1

    r0, _ = f_scaled(u_hat)
    state = {"base": float(r0 @ r0), "rebased": 0.0}  # the minimum of sum r~^2, shared by all profiles
    u_fit = u_hat.copy()
    centre_drop = 0.0
    if o.recentre:  # the minimum of the profile's own residual (e.g. at a tighter solver tolerance)
        every = list(range(p))
        refresh, cost = refresher(lambda x: x, every)
        x, _, ssq, ok, nfev, _ = broyden_refit(f_scaled, u_hat, Jt, lo, hi, o.inner_max_evaluations, o.inner_tol,
                                               refresh, cost)
        if ok and ssq < state["base"]:
            log.info("profile centre: sum of squares %.4g lower %.3g standard errors from the fit's optimum "
                     "(%d evaluations)", state["base"] - ssq,
                     float(np.max(np.abs(x - u_hat) / np.sqrt(np.maximum(np.diag(cov), 1e-300)))), nfev)
            u_hat, centre_drop, state["base"] = x, state["base"] - ssq, ssq
    q = threshold(n - p, o.level)
    t = math.sqrt(q)
    out: dict[int, ProfileInterval] = {}
    def one(i: int) -> ProfileInterval:
        """The profile interval of coordinate ``i``."""
        wall = time.perf_counter()
        if state["rebased"] > o.rebase_limit:  # the intervals are rejected anyway (issues()): stop here
            return ProfileInterval(i, ProfileEnd(float(u_hat[i]), False, False),
                                   ProfileEnd(float(u_hat[i]), False, False), 0, 0.0, 0.0,
                                   float(u_hat[i]), float(u_hat[i] - u_fit[i]))
        free = [j for j in range(p) if j != i]
        se = math.sqrt(max(cov[i, i], 0.0))
        path = cov[free, i] / cov[i, i] if cov[i, i] > 0 else np.zeros(len(free))
        evals = [0]
        rebased_before = state["rebased"]
        # profile points of this parameter: [v, ssq, x] (ssq = sum r~^2 of the re-fit; inf if it failed)
        pts: list[list] = [[float(u_hat[i]), state["base"], u_hat[free].copy()]]

        def profile_at(v, Jf):
            # start: the nuisance path through the two nearest resolved points on this side
            # (secant), or the linearised conditional optimum from the estimate (module doc)
            side_pts = sorted((pt for pt in pts if math.isfinite(pt[1]) and (pt[0] - u_hat[i]) * (v - u_hat[i]) >= 0),
                              key=lambda pt: abs(pt[0] - v))
            a = side_pts[0]
            if len(side_pts) > 1 and side_pts[1][0] != a[0]:
                b = side_pts[1]
                x0 = a[2] + (a[2] - b[2]) * ((v - a[0]) / (a[0] - b[0]))
            else:
                x0 = a[2] + path * (v - a[0])

            def full(x):
                u = u_hat.copy()
                u[i] = v
                u[free] = x
                return u

            def g(x):
                return f_scaled(full(x))

            refresh, cost = refresher(full, free)
            x, _, ssq, ok, nfev, Jf = broyden_refit(g, x0, Jf, lo[free], hi[free], o.inner_max_evaluations,
                                                    o.inner_tol, refresh, cost)
            evals[0] += nfev
            if not ok:
                return math.inf, x, Jf
            if ssq < state["base"] - o.inner_tol:  # below the fit's minimum: re-base (module doc)
                log.info("profile of coordinate %d: sum of squares %.4g below the fit's minimum at u = %.6g; "
                         "re-based", i, state["base"] - ssq, v)
                state["rebased"] += state["base"] - ssq
                state["base"] = ssq
                state["lowest"] = full(x).copy()  # a restart point for the optimiser (module doc)
            return ssq, x, Jf

        def h_of(ssq):
            return math.sqrt(max(ssq - state["base"], 0.0)) if math.isfinite(ssq) else math.inf

        ends = []
        for side in (-1.0, 1.0):
            bound = float(lo[i] if side < 0 else hi[i])
            Jf = Jt[:, free].copy()
            first = len(pts)
            v = float(np.clip(u_hat[i] + side * t * se, lo[i], hi[i])) if se > 0 else bound
            end = None if state["rebased"] <= o.rebase_limit else ProfileEnd(float(u_hat[i]), False, False)
            illinois = 0  # >0: the outside end was kept that many times in a row, <0: the inside end
            for _ in range(o.max_points if end is None else 0):
                if v == float(u_hat[i]):  # the estimate is at this bound
                    end = ProfileEnd(v, True, True)
                    break
                ssq, x, Jf = profile_at(v, Jf)
                pts.append([v, ssq, x])
                if state["rebased"] > o.rebase_limit:
                    log.warning("the profile went %.3g below the fit's optimum (more than rebase_limit %g): "
                                "the fit stopped short of a minimum; profiles stopped", state["rebased"],
                                o.rebase_limit)
                    end = ProfileEnd(v, False, False)
                    break
                h = h_of(ssq)
                if abs(h - t) <= o.tol * t:
                    end = ProfileEnd(v, False, True)
                    break
                if h < t and v == bound:
                    end = ProfileEnd(v, True, True)
                    break
                mine = [pt for pt in pts if (pt[0] - u_hat[i]) * side >= 0]
                ins = [pt for pt in mine if h_of(pt[1]) < t]
                outs = [pt for pt in mine if h_of(pt[1]) >= t]
                if not ins:  # re-based so far that even the estimate is outside: no interval (issues())
                    end = ProfileEnd(v, False, False)
                    break
                a = max(ins, key=lambda pt: abs(pt[0] - u_hat[i]))  # farthest inside
                if not outs:  # secant through the two farthest inside points, expansion limited
                    b = sorted(ins, key=lambda pt: abs(pt[0] - u_hat[i]))[-2] if len(ins) > 1 else pts[0]
                    ha, hb = h_of(a[1]), h_of(b[1])
                    slope = (ha - hb) / (a[0] - b[0]) if a[0] != b[0] else 0.0
                    limit = u_hat[i] + o.max_expand * (a[0] - u_hat[i])
                    cand = a[0] + (t - ha) / slope if slope * side > 0 else limit
                    if abs(cand - u_hat[i]) > abs(limit - u_hat[i]):
                        cand = limit
                    v = float(np.clip(cand, lo[i], hi[i]))
                    continue
                b = min(outs, key=lambda pt: abs(pt[0] - u_hat[i]))  # nearest outside
                illinois = (max(illinois, 0) + 1) if h >= t else (min(illinois, 0) - 1)
                ha, hb = h_of(a[1]), h_of(b[1])
                if abs(b[0] - a[0]) <= 2 * o.tol * abs(b[0] - u_hat[i]):
                    # bracketed to 2 tol of its distance: the end is known to tol (a cliff in the
                    # profile, e.g. a contact event appearing, never gives |h - t| <= tol t)
                    v_end = (a[0] + (t - ha) * (b[0] - a[0]) / (hb - ha) if math.isfinite(hb) and hb != ha
                             else 0.5 * (a[0] + b[0]))
                    end = ProfileEnd(float(v_end), False, True)
                    break
                if not hb <= 2 * t or abs(illinois) >= 3:  # bisection: far outside or failed, or slow progress
                    v = 0.5 * (a[0] + b[0])
                    continue
                fa, fb = ha - t, hb - t
                if illinois >= 2:  # the inside end stayed twice: halve its weight ... and vice versa
                    fa *= 0.5 ** (illinois - 1)
                elif illinois <= -2:
                    fb *= 0.5 ** (-illinois - 1)
                cand = b[0] - fb * (b[0] - a[0]) / (fb - fa) if fb != fa else 0.5 * (a[0] + b[0])
                lo_ab, hi_ab = min(a[0], b[0]), max(a[0], b[0])
                w = hi_ab - lo_ab
                v = float(np.clip(cand, lo_ab + 0.02 * w, hi_ab - 0.02 * w))
            mine = [pt for pt in pts[first:]]
            if end is None:  # not resolved within max_points: interpolated inside the bracket, flagged
                ins = [pt for pt in [pts[0]] + mine if h_of(pt[1]) < t] or [pts[0]]
                outs = [pt for pt in mine if h_of(pt[1]) >= t]
                a = max(ins, key=lambda pt: abs(pt[0] - u_hat[i]))
                if outs and math.isfinite(h_of(min(outs, key=lambda pt: abs(pt[0] - u_hat[i]))[1])):
                    b = min(outs, key=lambda pt: abs(pt[0] - u_hat[i]))
                    ha, hb = h_of(a[1]), h_of(b[1])
                    v_end = a[0] + (t - ha) * (b[0] - a[0]) / (hb - ha) if hb != ha else 0.5 * (a[0] + b[0])
                elif outs:
                    v_end = 0.5 * (a[0] + min(outs, key=lambda pt: abs(pt[0] - u_hat[i]))[0])
                else:  # never reached the threshold: the end lies beyond the farthest point, open
                    v_end = a[0]
                end = ProfileEnd(float(v_end), not outs, False)
                log.warning("profile of coordinate %d did not resolve its %s end in %d points", i,
                            "lower" if side < 0 else "upper", o.max_points)
            end.points = [(float(pt[0]), float(pt[1] - state["base"])) for pt in mine]
            ends.append(end)
        return ProfileInterval(i, ends[0], ends[1], evals[0], time.perf_counter() - wall,
                               state["rebased"] - rebased_before, float(u_hat[i]), float(u_hat[i] - u_fit[i]))

    for count, i in enumerate(indices):
        out[i] = one(i)
        if progress is not None:
            progress(count + 1, len(indices))
    for pr in out.values():
        pr.centre_drop = centre_drop
        pr.rebased_total = state["rebased"]
        pr.lowest_u = state.get("lowest")
    return out
