r"""Bounded nonlinear least squares (scipy ``least_squares``, trust-region reflective).

The optimiser minimises :math:`\tfrac12\sum_i \rho(r_i(u)^2)` over the unit box of the scaled
coordinates (:mod:`~xh_dae.estimation.parameters`) by scipy's ``trf`` method — a Gauss–Newton /
Levenberg–Marquardt trust-region method that uses :math:`J^\mathsf{T}J` as the Hessian — with the
Jacobian of :class:`~xh_dae.estimation.problem.Problem` (forward differences by default; IDAS
forward sensitivities with ``jacobian="sensitivities"``), and ``x_scale="jac"``. ``loss`` other
than ``"linear"`` (``soft_l1``, ``huber``, ``cauchy``, ``arctan``) downweights outliers beyond
``f_scale`` noise standard deviations.

Multistart. The starting points come from :class:`~xh_dae.estimation.initialise.Initialiser`
(seeded scan of the smoothed cost): the best candidate is continued and fitted; if the fitted
reduced :math:`\chi^2` exceeds ``accept_chi2`` (the fit explains the data worse than the noise
would allow: a local minimum, or model error), it is walked along the rod-preload valley (below)
and the next candidate is tried (``max_starts``). If none is accepted and the best is not
confirmed, a second, thorough pass (:meth:`InitOptions.thorough`: a finer scan whose refined
points join the first pass's, profiled valley scans, finer bins, three smoothing widths)
supplies up to ``max_starts_thorough`` more; the best fit is kept. Easy
cases thus cost one fast pass, hard ones (light crosshead, estimates near a bound) more.
``accept_chi2 = 1.05``: at the truth the reduced χ² is 1 ± (2/n)^½ (± 0.02 for 4 840 residuals),
times the ratio of true to estimated noise variance (the second-difference estimate runs a few
per cent high), while the local minima of the recovery study left χ² 1.1–4. With real data and
model error no start may be accepted: then all starts are tried and the best fit is returned.

Jacobian. The iterations use serial forward differences (step 1e-4 in ``u``, a few per cent
of column error against the sensitivities, harmless for Gauss–Newton): one simulation per
parameter, where IDAS forward sensitivities take the time of about 4 per parameter (integrated
over one more warm-up revolution,
:meth:`~xh_dae.estimation.simulate.Simulator.simulate_with_sensitivities`). With ``secant`` = k
≥ 1, k accepted points between two computed Jacobians get Broyden-updated ones, which cost no
simulation (:mod:`~xh_dae.estimation.local`, "Secant Jacobians"). Off by default (0): its less
precise stops leave two starts that end in one minimum further apart than
:mod:`~xh_dae.estimation.confirm` accepts, so a minimum of pure model error goes unconfirmed
(``reports/estimation/mismatch/discussion.md``). The covariance uses
one sensitivity Jacobian at the optimum (``covariance_jacobian``), so the standard errors carry
no finite-difference error.

Workers. With ``workers`` ≥ 2 the forward-difference points, the initialisation's scans and the
valley walk's neighbour fits (two at a time, made ahead of the walk's rules) run on that many
Dask worker processes (:mod:`~xh_dae.estimation.local`). Every residual is computed by the same
code on the same input wherever it runs, and the workers' linear algebra rounds as this
process's (:class:`~xh_dae.parallel.PointRunner` ``blas_threads="inherited"``), so the fit ends
where the serial fit ends, to the bit; only its wall time and its simulation counts differ
(fits made ahead and not needed, points not cached here; ``benchmarks/bench_fit.py`` measures both).

Polish: at the optimum the exact (sensitivity) Jacobian checks whether a Gauss–Newton step
would still lower the cost by more than ``polish_tol``; if so the fit continues with that
Jacobian (:meth:`Optimiser._polish`).

Warm-up: after the fit, one more warm-up revolution is simulated at the optimum; if the model
changes by more than ``periodic_tol`` (0.01) noise standard deviations RMS, the warm-up is
lengthened and the fit repeated from the optimum (up to ``max_warmup`` revolutions).

Convergence: scipy's ``status > 0`` (``ftol``, ``xtol`` or ``gtol`` met) within
``max_evaluations``; the defaults ``xtol = ftol = 1e-6`` resolve ``u`` to well below the
standard errors at 1 % noise. A fit *explains the data* when its reduced χ² is at most
``chi2_max`` (1.10). On a real record it never does (the model is not the machine), so a larger
χ² is a model-adequacy warning, not a failure, when the minimum is *confirmed*. The known source
of wrong minima is the rod-preload valley d·E·I = const, whose cost has a row of local minima
(:mod:`~xh_dae.estimation.valley`): every start that does not explain the data is therefore
walked along it (:func:`~xh_dae.estimation.valley.walk`: local fits from the neighbouring valley
points, moving on while they end lower), and the best minimum of a pass is confirmed when none
of its neighbours ends lower and two starts ended in it; the thorough pass is then skipped, since
more starts cannot lower a misfit that is model error. Both starts of the fast pass are fitted
and walked, because a start can end in a wrong mass basin whose minimum holds along its valley,
and then only the other start can find the truth (the case that showed it:
``reports/estimation/mismatch/discussion.md``). The rule and its fallback where there is no
valley to walk: :mod:`~xh_dae.estimation.confirm`. An unconfirmed fit above ``chi2_max`` may sit
in a wrong basin and is *not converged* (exit 1).

Continuation: every start is first fitted on the residual band-limited to ``continuation``
(300 Hz, :meth:`~xh_dae.estimation.problem.Problem.set_lowpass`), where the bounce details that
make the landscape rough in the contact parameters are filtered out, then on the full residual.

Restarts (``ci = "profile"``): when the profile finds a re-fitted point below the fit's optimum
by more than ``ProfileOptions.rebase_limit`` — the case in which its intervals are rejected
because the fit stopped short of a minimum — the fit is continued from that point and profiled
again, at most ``max_restarts`` times (:meth:`Optimiser._restart`, which gives the threshold's
reason and what is recorded). A fit with reduced χ² above ``chi2_max`` gets no profile and hence
no restart.

Intervals: ``ci = "sandwich"`` (default) reports 95 % intervals from the Newey–West covariance of
:mod:`~xh_dae.estimation.result` (``hac_lag_deg`` of crank angle), per parameter the wider of it
and the linearised one; ``ci = "linear"`` the linearised intervals; ``ci = "profile"`` the
profile-likelihood intervals of the target parameters of a converged least-squares fit
(:mod:`~xh_dae.estimation.profile`, ``profile`` its options), falling back to the linearised
interval, with the reason in ``ci95_note``, where the profile cannot be trusted. The sandwich
and linearised intervals of a fit with reduced χ² above 1 are widened by the model error the
excess misfit can cause (``model_error``, :func:`~xh_dae.estimation.result.model_error_factor`;
``ci95_method`` then ends in ``"+model-error"`` and ``settings["model_error"]`` gives the factor).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SolverError, UsageError
from .adequacy import model_adequacy
from .initialise import Initialiser, InitOptions
from .local import LocalSettings, local_fit, local_fits
from .problem import JACOBIANS, Problem
from .profile import CI_METHODS, ProfileOptions, profile_intervals
from . import confirm, valley
from .result import (CORRELATION_LIMIT, HAC_LAG_DEG, MODEL_ERROR_KAPPA, WEAK_HALF_WIDTH, Estimate, FitResult,
                     covariance, derived_estimates, identifiability, model_error_factor, sandwich_covariance,
                     t_quantile)
from .valley import WalkOptions

log = logging.getLogger(__name__)

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
#: distance from a bound (in the unit-box coordinate u) below which an estimate is "at the bound"
_AT_BOUND = 1e-6


@dataclass
class OptimiserOptions:
    """Settings of :class:`Optimiser` (module doc).

    ``chi2_max`` is the largest reduced χ² of a fit that explains the data; ``ci``
    (``"sandwich"``, ``"linear"`` or ``"profile"``) how the 95 % intervals are computed
    (:mod:`~xh_dae.estimation.result`), ``hac_lag_deg`` the sandwich's window in crank angle,
    ``model_error`` the κ of the model-error widening of the sandwich and linearised intervals
    (:func:`~xh_dae.estimation.result.model_error_factor`; 0 turns it off),
    ``profile`` the :class:`~xh_dae.estimation.profile.ProfileOptions`.
    """

    jacobian: str = "fd"
    fd_step: float = 1e-4
    covariance_jacobian: str = "sensitivities"
    workers: int | None = None
    loss: str = "linear"
    f_scale: float = 3.0
    max_evaluations: int = 60
    xtol: float = 1e-6
    ftol: float = 1e-6
    gtol: float = 1e-8
    accept_chi2: float = 1.05
    max_starts: int = 2
    max_starts_thorough: int = 4
    periodic_tol: float = 0.01
    max_warmup: int = 4
    polish_tol: float = 0.05
    polish_rounds: int = 2
    chi2_max: float = 1.10
    max_restarts: int = 2
    continuation: tuple = (300.0,)
    continuation_evaluations: int = 15
    secant: int = 0
    valley: WalkOptions = field(default_factory=WalkOptions)
    ci: str = "sandwich"
    hac_lag_deg: float = HAC_LAG_DEG
    model_error: float = MODEL_ERROR_KAPPA
    profile: ProfileOptions = field(default_factory=ProfileOptions)
    init: InitOptions = field(default_factory=InitOptions)
    thorough: InitOptions | None = field(default_factory=InitOptions.thorough)

    def validate(self) -> None:
        """Raise :class:`~xh_dae.errors.UsageError` for an inconsistent option."""
        if self.jacobian not in JACOBIANS:
            raise UsageError(f"unknown --jacobian {self.jacobian!r}", f"use one of {', '.join(JACOBIANS)}")
        if self.loss not in LOSSES:
            raise UsageError(f"unknown --loss {self.loss!r}", f"use one of {', '.join(LOSSES)}")
        if not self.f_scale > 0:
            raise UsageError("--f-scale must be > 0", "outlier threshold in noise standard deviations, e.g. 3")
        if not 0 < self.fd_step < 0.1:
            raise UsageError(f"--fd-step {self.fd_step} is out of range", "use 1e-5 ... 1e-2")
        if self.covariance_jacobian not in JACOBIANS + ("same",):
            raise UsageError(f"unknown covariance Jacobian {self.covariance_jacobian!r}",
                             "use sensitivities, fd or same")
        if self.max_evaluations < 2:
            raise UsageError("--max-evaluations must be >= 2", "e.g. 60")
        if isinstance(self.secant, bool) or not isinstance(self.secant, int) or self.secant < 0:
            raise UsageError(f"--secant {self.secant!r} must be an integer >= 0",
                             "Broyden-updated Jacobians between computed ones, e.g. 3 (0: every Jacobian computed)")
        if self.ci not in CI_METHODS:
            raise UsageError(f"unknown --ci {self.ci!r}", f"use one of {', '.join(CI_METHODS)}")
        if self.max_restarts < 0:
            raise UsageError(f"max_restarts {self.max_restarts} must be >= 0", "e.g. 2")
        if not self.model_error >= 0:
            raise UsageError(f"--model-error {self.model_error} must be >= 0", f"e.g. {MODEL_ERROR_KAPPA}, or 0 for no widening")
        if not self.hac_lag_deg >= 0:
            raise UsageError(f"hac_lag_deg {self.hac_lag_deg} must be >= 0", f"e.g. {HAC_LAG_DEG}")
        if not self.chi2_max > 0:
            raise UsageError(f"--chi2-max {self.chi2_max} must be > 0", "e.g. 1.1")
        self.profile.validate()
        self.init.validate()
        self.valley.validate()
        if self.thorough is not None:
            self.thorough.validate()

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("jacobian", "fd_step", "covariance_jacobian", "workers", "loss", "f_scale",
                                             "max_evaluations", "xtol", "ftol", "gtol", "accept_chi2",
                                             "max_starts", "max_starts_thorough", "periodic_tol",
                                             "max_warmup", "polish_tol", "polish_rounds", "chi2_max", "max_restarts", "ci",
                                             "continuation",
                                             "continuation_evaluations", "secant",
                                             "hac_lag_deg", "model_error")}
        d["profile"] = dict(self.profile.__dict__)
        d["init"] = dict(self.init.__dict__)
        d["thorough"] = dict(self.thorough.__dict__) if self.thorough is not None else None
        d["valley"] = dict(self.valley.__dict__)
        return d


def _interval(it, u: float, half: float) -> tuple[float, float]:
    """``u ± half`` in physical units (through the parameter's transformation)."""
    return it.from_u(u - half), it.from_u(u + half)


class Optimiser:
    """Fits a :class:`~xh_dae.estimation.problem.Problem` (module doc)."""

    def __init__(self, options: OptimiserOptions | None = None):
        self.options = options or OptimiserOptions()
        self.options.validate()

    def _local(self, problem: Problem, u0: np.ndarray, staged: bool = False, max_evaluations: int | None = None):
        """:func:`~xh_dae.estimation.local.local_fit` with these options."""
        return local_fit(problem, u0, LocalSettings.of(self.options), staged, max_evaluations)

    def _walk(self, problem: Problem, res, staged: bool = True):
        """The rod-preload valley walk from ``res`` (:func:`~xh_dae.estimation.valley.walk`); its
        neighbours' capped fits side by side when the problem has workers."""
        if not valley.applicable(problem.pvec):
            return res, {"done": False, "reason": "subsidence and rod_bending_stiffness are not both fitted"}

        def local(u0, max_evaluations):
            return self._local(problem, u0, staged=staged and max_evaluations is not None,
                               max_evaluations=max_evaluations)

        def many(starts, max_evaluations):
            if not problem.parallel:  # the workers were given up (Problem.on_workers): none ahead
                return None
            return local_fits(problem, LocalSettings.of(self.options),
                              [(u0, staged, max_evaluations) for u0 in starts])
        dof = max(problem.n_residuals - len(problem.pvec), 1)
        return valley.walk(problem, local, res, self.options.valley, stop_cost=0.5 * self.options.accept_chi2 * dof,
                           local_many=many if problem.parallel else None)

    def run(self, problem: Problem, progress=None) -> FitResult:
        """Initialise, fit, and assemble the :class:`FitResult`."""
        wall = time.perf_counter()
        pvec = problem.pvec
        u_init = pvec.u0()
        initial_cost = problem.full_cost(u_init)
        dof = max(problem.n_residuals - len(pvec), 1)
        init_report = None
        fits = []
        try:
            if self.options.init.enabled:
                t_ini = time.perf_counter()
                passes = [("fast", self.options.init, self.options.max_starts)]
                if self.options.thorough is not None:
                    passes.append(("thorough", self.options.thorough, self.options.max_starts_thorough))
                reports, pass_reports, accepted, confirmed, seeds = [], [], False, False, None
                walks = []
                for label, iopts, max_starts in passes:
                    ini = Initialiser(problem, iopts)
                    for k, u_start in enumerate(ini.starts(seeds)):
                        sims_before = problem.counters.simulations
                        res = self._local(problem, u_start, staged=True)
                        chi2 = 2 * problem.full_cost(res.x) / dof
                        log.info("%s start %d: fitted reduced chi^2 %.4g at %s", label, k + 1, chi2,
                                 ", ".join(f"{n} = {v:.6g}" for n, v in pvec.values(res.x).items()))
                        walked = {"done": False, "reason": "the start explains the data"}
                        if chi2 > self.options.accept_chi2:  # test the minimum against its valley neighbours
                            res, walked = self._walk(problem, res)
                            chi2 = 2 * problem.full_cost(res.x) / dof
                        reports.append({"pass": label, "start": pvec.values(u_start), "fitted": pvec.values(res.x),
                                        "fitted_chi2_reduced": chi2, "status": int(res.status), "valley": walked,
                                        "simulations": problem.counters.simulations - sims_before})
                        fits.append((chi2, res, u_start))
                        walks.append(walked)
                        if progress is not None:
                            progress(len(reports), None)
                        if chi2 <= self.options.accept_chi2:
                            accepted = True
                            break
                        if k + 1 >= max_starts:
                            break
                    # model error, not a wrong basin (confirm module): more starts cannot help
                    if not accepted and confirm.confirmed(pvec, fits, walks):
                        confirmed = True
                        log.info("the minimum holds (reduced chi^2 %.4g): the misfit is model error, not a "
                                 "local minimum", min(f[0] for f in fits))
                    pass_reports.append({"pass": label, **ini.report()})
                    if accepted or confirmed:
                        break
                    seeds = ini.refined  # the thorough pass starts from the fast pass's refinements
                    log.info("no start of the %s pass explained the data (reduced chi^2 > %g)", label,
                             self.options.accept_chi2)
                init_report = {"passes": pass_reports, "wall_s": time.perf_counter() - t_ini,
                               "accept_chi2": self.options.accept_chi2, "accepted": accepted,
                               "confirmations": confirm.confirmations(problem.pvec, fits), "fits": reports,
                               "simulations": sum(r["simulations"] for r in pass_reports),
                               "strategy": pass_reports[0]["strategy"]}
            else:
                res = self._local(problem, u_init)
                walked = {"done": False, "reason": "the fit explains the data"}
                if 2 * problem.full_cost(res.x) / dof > self.options.accept_chi2:
                    res, walked = self._walk(problem, res, staged=False)
                fits.append((2 * problem.full_cost(res.x) / dof, res, u_init))
                walks = [walked]
            k_best = min(range(len(fits)), key=lambda k: fits[k][0])
            chi2, res, _ = fits[k_best]
            walked = walks[k_best]
            confirmed = confirm.confirmed(pvec, fits, walks)
            res, periodic = self._periodic(problem, res)
            res, polish = self._polish(problem, res)
            result = self._assemble(problem, res, initial_cost, init_report, wall, confirmed)
            result.settings["valley"] = walked
            restarts = []
            while True:  # the profile found a lower point: continue the fit from it (module doc)
                new = self._restart(problem, res, result, restarts)
                if new is None:
                    break
                res, periodic, polish = new
                result = self._assemble(problem, res, initial_cost, init_report, wall, confirmed)
            result.settings["periodicity"] = periodic
            result.settings["polish"] = polish
            if restarts:
                result.evaluations["restarts"] = len(restarts)
                result.evaluations["restart_simulations"] = sum(r["simulations"] for r in restarts)
                result.evaluations["rejected_profile_simulations"] = sum(r["profile_simulations"] for r in restarts)
                result.settings["restarts"] = restarts
                if result.profile is not None:
                    result.profile["restarts"] = restarts
        finally:
            problem.close()
        return result

    def _restart(self, problem: Problem, res, result: FitResult, restarts: list):
        r"""Continue the fit from a point the profile found below the optimum (module doc).

        Due when the profile's lowest re-fitted point has a Σ r̃² (the sum of squares scaled by the
        fit's residual variances, :mod:`~xh_dae.estimation.profile`) below the optimum's by more
        than ``ProfileOptions.rebase_limit`` (0.25: the cost ½Σr² lower by 0.125 s², 3 % of the
        profile threshold q s²/2 with q = 3.84). A smaller drop leaves the intervals trusted, and
        continuing would move the estimates by less than 0.25/(2q) ≈ 3 % of a half-width. The
        continued fit (``_local``, the warm-up check, the polish) is kept only if its cost is below
        the old one. Recorded in ``evaluations["restarts"]``, ``["restart_simulations"]``,
        ``["rejected_profile_simulations"]`` and ``profile["restarts"]`` / ``settings["restarts"]``.

        Parameters
        ----------
        problem
            The fitted problem.
        res
            The least-squares result the profile started from.
        result
            Its assembled :class:`FitResult` (``result.profile`` the profile report).
        restarts
            The restarts so far; the record of this one is appended.

        Returns
        -------
        tuple or None
            ``(res, periodicity, polish)`` of the continued fit, or None when no restart is
            due (no profile below the optimum by more than ``rebase_limit``, ``max_restarts``
            reached) or the continued fit did not lower the cost at the fit's tolerance.
        """
        prof = result.profile or {}
        drop = float(prof.get("below_centre", 0.0))
        low = prof.get("lowest_u")
        if (not prof.get("done") or low is None or drop <= self.options.profile.rebase_limit
                or len(restarts) >= self.options.max_restarts):
            return None
        before = float(problem.cost(res.x))
        sims0, t0 = problem.counters.simulations, time.perf_counter()
        rec = {"from_u": [float(v) for v in low], "profile_drop": drop,
               "profile_simulations": int(prof.get("simulations", 0)), "cost_before": before}
        restarts.append(rec)
        log.info("restart %d: the profile found a sum of squares %.3g (scaled) below the optimum; continuing "
                 "the fit from %s", len(restarts), drop,
                 ", ".join(f"{n} = {v:.6g}" for n, v in problem.pvec.values(np.asarray(low)).items()))
        try:
            new = self._local(problem, np.asarray(low, dtype=float))
            after = float(problem.cost(new.x))
            rec.update(cost_after=after, status=int(new.status))
            if not after < before:
                rec["accepted"] = False
                log.info("restart %d: cost %.6g not below %.6g: the fit stands", len(restarts), after, before)
                return None
            new, periodic = self._periodic(problem, new)
            new, polish = self._polish(problem, new)
        except (SolverError, ParameterError) as e:
            rec.update(accepted=False, error=str(e))
            log.warning("restart %d failed (%s): the fit stands", len(restarts), e)
            return None
        finally:
            rec["simulations"] = problem.counters.simulations - sims0
            rec["wall_s"] = time.perf_counter() - t0
        rec["accepted"] = True
        rec["cost_after"] = float(problem.cost(new.x))
        rec["fitted"] = problem.pvec.values(new.x)
        log.info("restart %d: cost %.6g -> %.6g (%d simulations, %.1f s) at %s; profiling again", len(restarts),
                 before, rec["cost_after"], rec["simulations"], rec["wall_s"],
                 ", ".join(f"{n} = {v:.6g}" for n, v in rec["fitted"].items()))
        return new, periodic, polish

    def _periodic(self, problem: Problem, res):
        r"""Check the warm-up is long enough at the optimum; if not, lengthen it and refit.

        The model's reported revolution must not change by more than ``periodic_tol`` noise
        standard deviations (RMS) when one more warm-up revolution is simulated. One warm-up
        revolution suffices on most of the parameter box, but a light crosshead far sunk (e.g.
        25 kg, d = 0.8 mm) still carries 0.4 m/s² RMS of start-up transient after one. The
        tolerance is tight because the standard errors are small: a systematic model error
        :math:`\delta` biases the estimates by about :math:`\|P_J\delta\|/\sigma` standard
        errors (:math:`P_J` the projection onto the Jacobian's columns), so with n residuals its
        RMS must stay well below :math:`\sigma\sqrt{p/n}` (≈ 0.03 σ for 3 parameters and 2
        revolutions of two channels at 10 kHz) for the intervals to keep their coverage.
        """
        checks = []
        while True:
            try:
                change = problem.periodicity(res.x)
            except (SolverError, ParameterError) as e:  # reported; the fit stands
                checks.append({"warmup": problem.sim.warmup, "error": str(e)})
                break
            worst = max(change.values())
            checks.append({"warmup": problem.sim.warmup, "rms_change_over_sigma": change})
            if worst <= self.options.periodic_tol or problem.sim.warmup >= self.options.max_warmup:
                break
            log.info("one more warm-up revolution changes the model by %.3g sigma: simulating %d "
                     "warm-up revolutions and refitting", worst, problem.sim.warmup + 1)
            problem.set_warmup(problem.sim.warmup + 1)
            res = self._local(problem, res.x)
        return res, {"warmup_revolutions": problem.sim.warmup, "tolerance_sigma": self.options.periodic_tol,
                     "checks": checks}

    # ------------------------------------------------------------------ result
    def _assemble(self, problem: Problem, res, initial_cost: float, init_report, wall,
                  confirmed: bool = False) -> FitResult:
        pvec = problem.pvec
        u = res.x
        ev = problem.evaluate(u)
        J, cov_method = self._final_jacobian(problem, res)
        n, p = J.shape
        blocks = [slice(k * problem.data.n, (k + 1) * problem.data.n) for k in range(len(problem.channels))]
        cov_u, s2 = covariance(J, ev.r, blocks, self.options.loss, self.options.f_scale)
        se_lin = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
        interval_method = "linear"
        if self.options.ci == "sandwich" and self.options.loss == "linear":
            lag = math.ceil(math.radians(self.options.hac_lag_deg) / (problem.omega * problem.data.dt))
            cov_h = sandwich_covariance(J, ev.r, blocks, lag)
            # the wider of the two per parameter: with white noise the linearised variance is exact
            # and the sandwich only adds its sampling noise (±10-15 % at 10° windows)
            se_h = np.sqrt(np.maximum(np.diag(cov_h), 0.0))
            scale = np.where(se_h > 0, np.maximum(se_h, se_lin) / np.where(se_h > 0, se_h, 1.0), 1.0)
            cov_u = cov_h * np.outer(scale, scale)
            interval_method = "sandwich"
        cost = problem.full_cost(u)
        chi2 = 2 * cost / max(n - p, 1)
        # does the fit explain the data? (the robust variance with a robust loss: outliers do not count)
        chi2_stat = chi2 if self.options.loss == "linear" else float(
            sum(v * (b.stop - b.start) for v, b in zip(s2, blocks)) / sum(b.stop - b.start for b in blocks))
        widen = model_error_factor(chi2_stat, n - p, self.options.model_error) if self.options.ci != "profile" else 1.0
        if widen > 1.0:  # the bias the excess misfit can cause (result module doc, "Model error")
            cov_u = cov_u * widen ** 2
            interval_method += "+model-error"
        se_u = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
        d = np.sqrt(np.outer(np.diag(cov_u), np.diag(cov_u)))
        corr = np.where(d > 0, cov_u / np.where(d > 0, d, 1.0), 0.0)
        np.fill_diagonal(corr, 1.0)
        tq = t_quantile(n - p)
        dxdu = pvec.dx_du(u)
        values = pvec.values(u)
        optimiser_converged = bool(res.status > 0) and ev.ok
        explains = bool(chi2_stat <= self.options.chi2_max)
        converged = optimiser_converged and (explains or confirmed)
        message = str(res.message)
        if optimiser_converged and not explains and confirmed:
            message += (f"; model-adequacy warning: reduced chi^2 {chi2_stat:.3g} > {self.options.chi2_max:g}, "
                        "the model does not explain the data to the noise level, but the minimum is confirmed "
                        "(no neighbouring minimum along the rod-preload valley is lower, and two starts ended "
                        "in it): the estimate "
                        "stands, its intervals include the model error")
        elif optimiser_converged and not explains:
            message += (f"; but the model does not explain the data: reduced chi^2 {chi2_stat:.3g} > "
                        f"{self.options.chi2_max:g} and the minimum was not confirmed against its valley (a wrong "
                        "basin, or a model error): NOT converged")
        profiles, profile_note, profile_info = self._profiles(problem, u, J, blocks, s2, converged)
        estimates, at_bound, too_wide, weak, weak_nuisance = {}, [], [], [], []
        for i, it in enumerate(pvec.items):
            x = values[it.name]
            lo_u, hi_u = u[i] - tq * se_u[i], u[i] + tq * se_u[i]
            open_ = (False, False)
            ci, ci_lin = _interval(it, u[i], tq * se_u[i]), _interval(it, u[i], tq * se_lin[i])
            if it.bounded:
                open_ = (bool(lo_u < 0.0), bool(hi_u > 1.0))
                if u[i] <= _AT_BOUND or u[i] >= 1 - _AT_BOUND:
                    at_bound.append(it.name)
                if 2 * tq * se_u[i] > 1.0 or not np.isfinite(se_u[i]):
                    (too_wide if it.role == "target" else weak_nuisance).append(it.name)
                elif it.role == "target" and (ci[1] - ci[0]) > 2 * WEAK_HALF_WIDTH * abs(x):
                    weak.append(it.name)
            est = Estimate(it.name, it.unit, float(x), float(abs(dxdu[i]) * se_u[i]), ci, it.initial,
                           (it.lower, it.upper), it.kind, ci95_method=interval_method, ci95_linear=ci_lin,
                           ci95_open=open_)
            issues = profiles[i].issues(float(u[i]), self.options.profile.rebase_limit) if i in profiles else []
            if i in profiles and not issues:
                pr = profiles[i]
                est.ci95 = (float(it.from_u(pr.lower.u)), float(it.from_u(pr.upper.u)))
                est.ci95_method = "profile"
                est.ci95_open = (pr.lower.open, pr.upper.open)
                if pr.lower.open and pr.upper.open and it.name not in too_wide:
                    too_wide.append(it.name)
            elif issues:  # the profile is not trusted: the linearised interval, and why
                est.ci95_note = "profile interval not used: " + "; ".join(issues)
                log.warning("%s: %s", it.name, est.ci95_note)
                profile_info.setdefault("not_used", {})[it.name] = issues
            elif profile_note and it.kind != "nuisance":
                est.ci95_note = profile_note
            estimates[it.name] = est
        targets = {it.name for it in pvec.targets}
        for i, j in zip(*np.nonzero(np.triu(np.abs(corr) > CORRELATION_LIMIT, 1))):
            for k in (i, j):  # a target that trades off against another parameter
                if pvec.items[k].name in targets and pvec.items[k].name not in weak + too_wide:
                    weak.append(pvec.items[k].name)
        ident = identifiability(J, pvec.names, corr, at_bound, too_wide, weak, weak_nuisance)
        derived = derived_estimates(pvec, estimates)
        model = ev.model or {}
        rms = {c: float(np.sqrt(np.mean((model[c] - problem.data.channels[c]) ** 2))) if model else float("nan")
               for c in problem.channels}
        adequacy = None
        if model:
            try:
                adequacy = model_adequacy(problem.data.time, problem.angles(values), problem.data.channels,
                                          model, problem.sigma, chi2_stat, self.options.chi2_max)
            except ValueError as e:  # e.g. a record too short for a spectrum: the fit stands
                adequacy = {"error": str(e)}
                log.warning("model adequacy not computed: %s", e)
        counters = problem.counters.to_dict()
        counters["jacobian_method"] = problem.jacobian_method
        counters["covariance_jacobian_method"] = cov_method
        counters["optimiser_function_evaluations"] = int(res.nfev)
        counters["optimiser_jacobian_evaluations"] = int(res.njev or 0)
        if profile_info and profile_info.get("done"):
            counters["profile_simulations"] = profile_info["simulations"]
            counters["profile_s"] = profile_info["wall_s"]
        if init_report:
            counters["initialisation_simulations"] = init_report["simulations"]
            counters["simulations"] += init_report["simulations"]
        settings = {"simulation": problem.sim.settings(), "optimiser": self.options.to_dict(),
                    "parameters": pvec.describe(), "channels": problem.channels,
                    "channel_sigma_prior_m_s2": problem.sigma,
                    "channel_sigma_posterior_m_s2": {c: problem.sigma[c] * math.sqrt(v)
                                                     for c, v in zip(problem.channels, s2)},
                    "model_error": {"kappa": self.options.model_error, "factor": widen,
                                    "chi2_reduced": chi2_stat, "dof": n - p, "interval_method": interval_method}}
        return FitResult(
            names=pvec.names, estimates=estimates, derived=derived, correlation=corr, covariance=cov_u,
            identifiability=ident, converged=converged, message=message, initial_cost=initial_cost,
            cost=cost, residual_rms=rms, noise_sigma=settings["channel_sigma_posterior_m_s2"],
            chi2_reduced=chi2, n_residuals=n, evaluations=counters,
            wall_s=time.perf_counter() - wall, settings=settings, initialisation=init_report,
            dataset=problem.data.describe(), angles_rad=problem.angles(values),
            measured=dict(problem.data.channels), fitted=model, optimiser_converged=optimiser_converged,
            explains_data=explains, chi2_statistic=chi2_stat, chi2_max=self.options.chi2_max,
            profile=profile_info, minimum_confirmed=confirmed, model_adequacy=adequacy)

    def _profiles(self, problem: Problem, u, J, blocks, s2, converged: bool):
        """Profile-likelihood intervals of the physical parameters (``ci="profile"``).

        Returns ``(index -> ProfileInterval, note, report)``; the note says why there are none
        (linear intervals asked for, a robust loss, a fit that did not converge, a failure).
        """
        if self.options.ci != "profile":
            return {}, "", None
        if self.options.loss != "linear":
            note = "profile intervals need the least-squares loss (a robust loss was used)"
        elif not converged:
            note = "profile intervals are computed for converged fits only"
        else:
            note = ""
        if note:
            return {}, note, {"done": False, "reason": note}
        pvec = problem.pvec
        idx = [pvec.index(it.name) for it in pvec.targets]
        lo, hi = pvec.u_bounds
        sims0, t0 = problem.counters.simulations, time.perf_counter()

        def fun(v):
            ev = problem.evaluate(v)
            return ev.r, ev.ok

        # a stale Broyden Jacobian of a re-fit is refreshed by the iterations' finite differences
        # (one simulation per physical parameter; phase and bias columns are analytic)
        jac = problem.jacobian if problem.jacobian_method == "fd" else None
        popts = self.options.profile
        rtol_fit = problem.sim.rtol
        if popts.rtol is not None and popts.rtol < rtol_fit:  # a smooth cost (ProfileOptions.rtol)
            problem.set_rtol(popts.rtol)
        try:
            prof = profile_intervals(fun, u, J, blocks, s2, idx, lo, hi, popts, jac=jac, jac_cost=len(idx))
        except (SolverError, ParameterError, np.linalg.LinAlgError) as e:  # pragma: no cover - defensive
            note = f"the profile failed ({e})"
            log.warning("%s; linearised intervals reported", note)
            return {}, note, {"done": False, "reason": note}
        finally:
            if problem.sim.rtol != rtol_fit:
                problem.set_rtol(rtol_fit)
        report = {"done": True, "simulations": problem.counters.simulations - sims0,
                  "wall_s": time.perf_counter() - t0, "options": dict(popts.__dict__),
                  "rtol": min(rtol_fit, popts.rtol or rtol_fit),
                  "parameters": {pvec.items[i].name: pr.to_dict() for i, pr in prof.items()}}
        first = next(iter(prof.values()), None)
        if first is not None and first.lowest_u is not None:
            report["below_centre"] = float(first.rebased_total)
            report["lowest_u"] = [float(v) for v in first.lowest_u]
        unresolved = [pvec.items[i].name for i, pr in prof.items()
                      if not (pr.lower.converged and pr.upper.converged)]
        if unresolved:
            report["unresolved"] = unresolved
        return prof, "", report

    def _polish(self, problem: Problem, res):
        r"""Check the optimum with the exact Jacobian; continue the fit if it is not one.

        The forward-difference Jacobian of the iterations is 1.5–6 % off (more near impacts),
        which can end the trust-region iteration early (``xtol``) short of the minimum. At the
        optimum the covariance's Jacobian (IDAS sensitivities) predicts the Gauss–Newton
        decrease :math:`\Delta = 	frac12(\|r\|^2 - \|r + J\delta\|^2)`,
        :math:`\delta = -J^+ r`; if :math:`\Delta` exceeds ``polish_tol`` (in units of the cost
        ½Σr², where 0.5 is one standard error for one parameter) the fit continues with that
        Jacobian (at most ``polish_rounds`` times).
        """
        method = self.options.covariance_jacobian
        if method in ("same", problem.jacobian_method) or self.options.loss != "linear":
            return res, {"done": False, "reason": "iterations already use the covariance's Jacobian or a robust loss"}
        rounds = []
        for _ in range(self.options.polish_rounds):
            saved = problem.jacobian_method
            problem.jacobian_method = method
            try:
                J = problem.jacobian(res.x)
                r = problem.residual(res.x)
                lo, hi = problem.pvec.u_bounds
                delta = np.linalg.lstsq(J, -r, rcond=None)[0]
                step = np.clip(res.x + delta, lo, hi) - res.x
                gain = 0.5 * float(r @ r - (r + J @ step) @ (r + J @ step))
                rounds.append({"predicted_decrease": gain})
                if gain <= self.options.polish_tol:
                    break
                log.info("the exact Jacobian predicts a further cost decrease of %.3g: continuing the fit", gain)
                before = problem.cost(res.x)
                new = self._local(problem, res.x)
                rounds[-1]["cost_before"], rounds[-1]["cost_after"] = before, float(problem.cost(new.x))
                if problem.cost(new.x) < before:
                    res = new
                else:
                    break
            except (SolverError, ParameterError) as e:
                rounds.append({"error": str(e)})
                break
            finally:
                problem.jacobian_method = saved
        return res, {"done": True, "rounds": rounds}

    def _final_jacobian(self, problem: Problem, res) -> tuple[np.ndarray, str]:
        """The Jacobian the covariance is computed from, and how it was obtained.

        By default IDAS forward sensitivities at the optimum (exact to the integration
        tolerance; forward differences at step 1e-4 are 1.5-6 % off, which would carry into the
        standard errors); falls back to the iterations' Jacobian if the sensitivity solve fails.
        """
        method = self.options.covariance_jacobian
        if method == "same" or method == problem.jacobian_method:
            if self.options.loss == "linear" and res.jac is not None:
                return np.asarray(res.jac, dtype=float), problem.jacobian_method
            return problem.jacobian(res.x), problem.jacobian_method
        saved = problem.jacobian_method
        problem.jacobian_method = method
        try:
            return problem.jacobian(res.x), method
        except (SolverError, ParameterError) as e:
            log.warning("the %s Jacobian at the optimum failed (%s); the covariance uses the %s Jacobian",
                        method, e.message, saved)
            problem.jacobian_method = saved
            return (np.asarray(res.jac, dtype=float) if self.options.loss == "linear" else problem.jacobian(res.x),
                    saved)
        finally:
            problem.jacobian_method = saved
