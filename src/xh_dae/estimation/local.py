r"""The local fit: bounded least squares from one start, in this process or on a Dask worker.

:func:`local_fit` is the one least-squares call of the optimiser (scipy ``least_squares``,
``trf``, ``x_scale="jac"``; :mod:`~xh_dae.estimation.optimiser`, module doc), optionally staged:
first on the residual band-limited to each ``continuation`` cut-off, then on the full residual.

Secant Jacobians (``secant`` = k ≥ 1, least-squares loss). ``trf`` asks for the Jacobian at
every accepted point; a forward-difference Jacobian costs one simulation per physical
parameter (seven with the contact nuisances and the crosshead mass), so the Jacobians are
most of a fit's simulations. :class:`SecantJacobian` computes it (:meth:`Problem.jacobian
<xh_dae.estimation.problem.Problem.jacobian>`) at the first point and after every k
Broyden-updated ones, :math:`J \leftarrow J + (\Delta r - J\Delta u)\,\Delta u^\mathsf{T}/
\Delta u^\mathsf{T}\Delta u` (:func:`~xh_dae.estimation.numerics.broyden_update`), which costs
none. The update is refused, and the Jacobian computed, when the last step's linear
prediction missed the residual change by more than :attr:`SecantJacobian.TRUST` of it (the
secant then says little about the slope); the nuisance columns, which cost no simulation, are
always computed. Only the path differs: every end point is one at which ``trf``'s tolerances
were met, and the polish and the covariance use an exact Jacobian at it
(:mod:`~xh_dae.estimation.optimiser`). What it saves and what it changes:
``reports/estimation/mismatch/discussion.md``.

:func:`local_fits` runs several independent local fits at once on the Dask workers of the
problem's parallel finite differences (:attr:`Problem.parallel
<xh_dae.estimation.problem.Problem.parallel>`), each on a replica of the problem
(:meth:`Problem.replica <xh_dae.estimation.problem.Problem.replica>`) with serial finite
differences. A residual is computed by the same code on the same input wherever it runs, so a
fit on a worker ends where it would end here, to the bit; only the wall time differs. The valley
walk uses it to fit neighbouring valley points side by side (:mod:`~xh_dae.estimation.valley`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..errors import ParameterError, SolverError
from .numerics import broyden_update
from .problem import Problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LocalSettings:
    """What a local fit is run with: the fields of :class:`~xh_dae.estimation.optimiser.OptimiserOptions`
    it needs (their meaning and defaults are there; build it with :meth:`of`)."""

    loss: str
    f_scale: float
    max_evaluations: int
    xtol: float
    ftol: float
    gtol: float
    continuation: tuple
    continuation_evaluations: int
    secant: int

    @classmethod
    def of(cls, options) -> LocalSettings:
        """The settings of :class:`~xh_dae.estimation.optimiser.OptimiserOptions` ``options``."""
        return cls(**{k: getattr(options, k) for k in cls.__dataclass_fields__})


def local_fit(problem: Problem, u0: np.ndarray, settings: LocalSettings, staged: bool = False,
              max_evaluations: int | None = None):
    """Least squares from ``u0`` (module doc).

    Parameters
    ----------
    problem
        The problem (its residual, Jacobian and bounds).
    u0
        Start in the unit-box coordinates.
    settings
        :class:`LocalSettings`.
    staged
        First fit the band-limited residual of each ``continuation`` cut-off (at most
        ``continuation_evaluations`` evaluations, tolerances 1e-4), then the full one.
    max_evaluations
        Cap of the full-residual stage (default ``settings.max_evaluations``).

    Returns
    -------
    scipy.optimize.OptimizeResult
        Of the full-residual stage.
    """
    s = settings
    u = np.asarray(u0, dtype=float)
    bounds = problem.pvec.u_bounds

    def jac():  # a new one per least_squares run: its secant state is that run's
        return SecantJacobian(problem, s.secant) if s.secant > 0 and s.loss == "linear" else problem.jacobian
    if staged:
        for fc in s.continuation:
            problem.set_lowpass(fc)
            try:
                u = least_squares(problem.residual, u, jac=jac(), bounds=bounds, method="trf",
                                  x_scale="jac", loss=s.loss, f_scale=s.f_scale,
                                  max_nfev=s.continuation_evaluations, xtol=1e-4, ftol=1e-4, gtol=s.gtol).x
            finally:
                problem.set_lowpass(None)
    return least_squares(problem.residual, u, jac=jac(), bounds=bounds, method="trf",
                         x_scale="jac", loss=s.loss, f_scale=s.f_scale,
                         max_nfev=max_evaluations or s.max_evaluations, xtol=s.xtol, ftol=s.ftol, gtol=s.gtol)


class SecantJacobian:
    """The Jacobian callable of one ``least_squares`` run (module doc, "Secant Jacobians").

    Parameters
    ----------
    problem
        The fitted problem; :meth:`Problem.jacobian
        <xh_dae.estimation.problem.Problem.jacobian>` computes the Jacobian.
    secant
        Broyden-updated Jacobians between two computed ones.
    """

    #: relative miss of the last step's linear prediction above which the update is refused
    TRUST = 0.5

    def __init__(self, problem: Problem, secant: int):
        self.problem, self.secant = problem, int(secant)
        self.nuisance = [i for i, it in enumerate(problem.pvec.items) if it.kind == "nuisance"]
        self.last = None  # (u, r, J) of the last call
        self.updated = 0  # updates since the last computed Jacobian

    def __call__(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        r = self.problem.residual(u)  # cached: trf evaluated it
        J = None
        if self.last is not None and self.updated < self.secant:
            u0, r0, J0 = self.last
            du, dr = u - u0, r - r0
            if np.any(du) and np.linalg.norm(dr - J0 @ du) <= self.TRUST * np.linalg.norm(dr):
                J = broyden_update(J0, dr, du)
                if self.nuisance:
                    J[:, self.nuisance] = self.problem.jacobian(u, physical=False)[:, self.nuisance]
                self.updated += 1
                self.problem.counters.secant_updates += 1
        if J is None:
            J = self.problem.jacobian(u)
            self.updated = 0
        self.last = (u.copy(), r.copy(), J)
        return J.copy()


def _local_point(item):
    """Dask point function: ``(replica, settings, u0, staged, max_evaluations)`` ->
    ``(result, evaluation at its x, counters)``; the result is the :class:`SolverError` /
    :class:`ParameterError` that stopped the fit, returned so that the caller gets it as such."""
    spec, settings, u0, staged, max_evaluations = item
    problem = Problem.from_replica(spec)
    try:
        res = local_fit(problem, u0, settings, staged, max_evaluations)
        ev = problem.evaluate(res.x)  # cached: the fit's last point
    except (SolverError, ParameterError) as e:
        return e, None, problem.counters
    return res, ev, problem.counters


def local_fits(problem: Problem, settings: LocalSettings, tasks: list[tuple]) -> list:
    """Independent local fits ``[(u0, staged, max_evaluations), ...]`` side by side (module doc).

    On the problem's workers when :attr:`~xh_dae.estimation.problem.Problem.parallel` and there
    is more than one task, else here one after the other. The workers' simulations and failures
    are added to ``problem.counters``, and each fit's end point to the problem's residual cache.

    Returns
    -------
    list
        Per task, in order: the ``least_squares`` result, or the :class:`SolverError` /
        :class:`ParameterError` that stopped that fit.
    """
    def here(task):
        u0, staged, cap = task
        try:
            return local_fit(problem, u0, settings, staged, cap)
        except (SolverError, ParameterError) as e:
            return e

    results = None
    if problem.parallel and len(tasks) > 1:
        spec = problem.replica()
        results = problem.on_workers(_local_point, [(spec, settings, np.asarray(u0, dtype=float), staged, cap)
                                                    for u0, staged, cap in tasks])
    if results is None:  # here, one after the other
        return [here(task) for task in tasks]
    if any(staged for _, staged, _ in tasks) and settings.continuation:
        problem.set_lowpass(None)  # where a staged fit here leaves it (and its cache cleared)
    out = []
    for task, pr in zip(tasks, results):
        if not pr.ok:  # not the model's failure (a lost worker): this fit here
            log.warning("a local fit on a Dask worker failed (%s); fitting it here", pr.error)
            out.append(here(task))
            continue
        res, ev, counters = pr.value
        problem.add_counters(counters)
        if ev is not None and problem.lowpass_hz is None:  # the replica ends on the full band
            problem.remember(ev)
        out.append(res)
    return out
