r"""The least-squares problem: weighted differences between measured and simulated channels.

For fitted coordinates :math:`u` (:class:`~xh_dae.estimation.parameters.ParameterVector`) the
residual stacks, channel after channel,

.. math::

    r_{c,i}(u) = \frac{g_c\,y^{model}_c(\theta_i; x(u)) + b_c - y_{c,i}}{\sigma_c},
    \qquad \theta_i = \begin{cases} \theta^{key}_i & \text{crank-angle column} \\
                                    \omega (t_i - t_0) + \varphi & \text{otherwise} \end{cases}

on the measured samples :math:`i`, with :math:`b_c` an optional sensor bias, :math:`g_c` an
optional sensor gain (1 when not fitted) and
:math:`\sigma_c` the channel's noise level, estimated from the data before the fit by the
second-difference estimator :func:`noise_level` (so channels of different size and noise get
their statistical weight, and :math:`\sum r^2 \approx n` at the optimum).

After the channels come one row per parameter with a Gaussian prior (the sensor gains by
default, :mod:`~xh_dae.estimation.parameters`, "Prior"): :math:`r_k = (x_k - x_{k,0})/\sigma_k`,
the penalty of a maximum a-posteriori fit. These rows are never band-limited.

A keyphasor record's model is driven by the measured crank angle
(:class:`~xh_dae.physics.drive.SplineDrive`) and simulated at the samples' own times, not folded.

Band limit. :meth:`Problem.set_lowpass` passes the residual (and with it the Jacobian) of every
channel through one zero-phase low-pass filter (Butterworth, order 4, forward and backward),
:math:`r \to F r`. The optimiser uses it as a continuation: a fit of the band-limited residual
sees the rigid-body motion and the timing of lift-offs and impacts, but not the bounce details
that make the full residual's landscape rough in the contact parameters; the fit then continues
on the full residual. Estimates, intervals and χ² are always those of the full residual.

A failed simulation (IDAS failure, invalid parameter combination) at a trial point does not stop
the fit: it is logged and gives the residual :data:`FAILED_RESIDUAL` in every entry (far larger
than any fitted residual), so the optimiser rejects the step.

Jacobian :math:`\partial r/\partial u`:

``"fd"``
    Forward differences in ``u`` with step ``fd_step`` (default 1e-4 of the bounded range:
    0.1 µm of d, relative steps of 2.3e-4 in mass and 1.1e-4 in E·I), one simulation per physical
    parameter, optionally spread over Dask workers (``workers``); a failed step is retried
    backwards. Measured against the sensitivities at rtol 1e-8 (default machine, d = 0.26 mm,
    78 kg): column errors 10–16 % at step 1e-3 (the spikes make the residual strongly nonlinear),
    1.5–2.8 % at 1e-4, and up to 80 % at 1e-5 (integration noise) — 1e-4 is the compromise.
``"sensitivities"``
    IDAS forward sensitivities of the augmented DAE
    (:class:`~xh_dae.solvers.SensitivityDAE`) w.r.t. the model parameters behind the fitted
    ones (``crosshead_mass`` tied to ``reciprocating_mass`` adds its column; E·I acts through
    ``rod_youngs_modulus``).

The phase column is exact in both: :math:`\partial r/\partial\varphi = g_c \dot y^{model}/(\omega\sigma)`
with the time derivative from the DAE's algebraic equations
(:meth:`~xh_dae.solvers.MechanismDAE.algebraic_rates`), computed only at the Jacobian's point,
from the states of the last evaluation when it is that point (no new integration; the rates cost
up to a third of a simulation, and most evaluations are trial or scan points that need none); a
bias column is :math:`1/\sigma_c`, a gain column :math:`y^{model}_c/\sigma_c`.
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, sosfiltfilt

from ..errors import ParameterError, SolverError, UsageError
from ..parallel import PointRunner
from ..physics.kinematics import crank_speed
from .dataset import Dataset
from .numerics import forward_jacobian
from .parameters import BIAS_PREFIX, DERIVED, GAIN_PREFIX, PHASE, ParameterVector
from .simulate import Simulator, fold, simulate_point, worker_simulator

log = logging.getLogger(__name__)

#: residual entry of a failed simulation (in units of the noise level)
FAILED_RESIDUAL = 1e3
JACOBIANS = ("fd", "sensitivities")


def noise_level(y: np.ndarray) -> float:
    r"""Robust white-noise level of a sampled signal from its second differences.

    For :math:`y_i = s_i + e_i` with white noise of variance :math:`\sigma^2` and a signal
    that is smooth on the sampling scale, :math:`\Delta^2 y_i = y_{i+1} - 2y_i + y_{i-1}` has
    variance :math:`6\sigma^2`; the median absolute deviation makes the estimate insensitive
    to the few samples at impacts: :math:`\hat\sigma = \mathrm{MAD}(\Delta^2 y)/(0.6745\sqrt6)`.
    """
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return float(np.std(y)) or 1.0
    d2 = y[2:] - 2 * y[1:-1] + y[:-2]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return mad / (0.6745 * math.sqrt(6.0))


@dataclass
class Evaluation:
    """One residual evaluation (cached by ``u``)."""

    u: np.ndarray
    r: np.ndarray
    ok: bool
    model: dict | None = None
    rates: dict | None = None
    error: str | None = None


@dataclass
class Counters:
    """Work done: simulations, sensitivity solves, Jacobians, failures, time in each.

    ``jacobians`` counts the Jacobians computed with their model columns, ``secant_updates``
    the Broyden-updated ones used instead (:mod:`~xh_dae.estimation.local`)."""

    simulations: int = 0
    sensitivity_solves: int = 0
    jacobians: int = 0
    secant_updates: int = 0
    failures: int = 0
    remote_simulations: int = 0
    simulation_s: float = 0.0
    jacobian_s: float = 0.0
    failed_points: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"simulations": self.simulations, "sensitivity_solves": self.sensitivity_solves,
                "jacobians": self.jacobians, "secant_updates": self.secant_updates,
                "failed_simulations": self.failures,
                "remote_simulations": self.remote_simulations,
                "simulation_s": self.simulation_s, "jacobian_s": self.jacobian_s}


class Problem:
    """Measured data, fitted parameters and the model: residuals and Jacobians (module doc).

    Parameters
    ----------
    dataset
        The measured channels.
    pvec
        Fitted parameters (with ``phase`` if the data has no crank-angle column).
    simulator
        The model runner (tolerances, rod modes, warm-up).
    sigma
        Channel -> noise level [m/s²]; default :func:`noise_level` of each channel.
    jacobian
        ``"fd"`` or ``"sensitivities"``.
    fd_step
        Forward-difference step in ``u``.
    workers
        ``None``/0/1: everything in this process; N ≥ 2: the finite-difference points, the
        initialisation's scans and the valley walk's local fits on a Dask cluster of N workers
        (:attr:`parallel`; the cluster starts on first use, :meth:`close` stops it).
    """

    def __init__(self, dataset: Dataset, pvec: ParameterVector, simulator: Simulator,
                 sigma: dict | None = None, jacobian: str = "fd", fd_step: float = 1e-4,
                 workers: int | None = None):
        if jacobian not in JACOBIANS:
            raise UsageError(f"unknown Jacobian method {jacobian!r}", f"use one of {', '.join(JACOBIANS)}")
        self.data = dataset
        self.pvec = pvec
        self.sim = simulator
        self.channels = dataset.channel_names
        self.omega = crank_speed(pvec.params)
        self.period = 2 * math.pi / self.omega
        self.sigma = {c: float(sigma[c]) if sigma and c in sigma else noise_level(dataset.channels[c])
                      for c in self.channels}
        for c in self.channels:  # noiseless data: a floor keeps the weights finite
            rms = float(np.sqrt(np.mean(dataset.channels[c] ** 2))) or 1.0
            self.sigma[c] = max(self.sigma[c], 1e-6 * rms)
        self.y = np.concatenate([dataset.channels[c] for c in self.channels])
        self.w = np.concatenate([np.full(dataset.n, 1.0 / self.sigma[c]) for c in self.channels])
        #: (index, mean, sigma) of each parameter with a prior: its residual row follows the channels
        self.priors = [(i, it.initial, float(it.prior_sigma)) for i, it in enumerate(pvec.items)
                       if it.prior_sigma is not None]
        for i, _, sd in self.priors:
            if not (math.isfinite(sd) and sd > 0):
                raise UsageError(f"the prior of {pvec.items[i].name} has standard deviation {sd:g}",
                                 "give a finite standard deviation > 0, or no prior")
        self.jacobian_method = jacobian
        self.fd_step = float(fd_step)
        self.workers = workers
        self.counters = Counters()
        self._cache: OrderedDict[bytes, Evaluation] = OrderedDict()
        self._fixed_fold = None if pvec.has_phase else fold(dataset.crank_angle if dataset.crank_angle
                                                            is not None else
                                                            self.omega * (dataset.time - dataset.time[0]),
                                                            self.omega)
        if getattr(simulator, "absolute_time", False):  # a measured drive: the samples' own times, no folding
            self._fixed_fold = (np.asarray(dataset.time, dtype=float), np.arange(dataset.n))
        self._runner = None
        self._last_sensitivity_jacobian: tuple = (None, None)
        #: (key of the last evaluation, its rates computed on demand from its run's states)
        self._rates_later: tuple = (None, None)
        self.lowpass_hz: float | None = None
        self._sos = None

    # ------------------------------------------------------------------ basics
    def set_lowpass(self, cutoff_hz: float | None) -> None:
        """Band-limit the residual to ``cutoff_hz`` (None: the full band; module doc); clears the cache."""
        nyquist = 0.5 * self.data.sample_rate
        if cutoff_hz is not None and not 0 < cutoff_hz:
            raise ValueError(f"cutoff {cutoff_hz} Hz must be > 0")
        use = cutoff_hz is not None and cutoff_hz < 0.9 * nyquist
        self.lowpass_hz = float(cutoff_hz) if use else None
        self._sos = butter(4, cutoff_hz / nyquist, output="sos") if use else None
        self._clear_cache()

    def band_limit(self, x: np.ndarray) -> np.ndarray:
        """The residual-shaped ``x`` (a vector or columns) through the residual's filter (prior rows as they are)."""
        if self._sos is None:
            return x
        n = self.data.n
        out = x.copy()
        for k in range(len(self.channels)):
            out[k * n:(k + 1) * n] = sosfiltfilt(self._sos, x[k * n:(k + 1) * n], axis=0)
        return out

    @property
    def n_residuals(self) -> int:
        """Rows of the residual: the channels' samples, then the priors."""
        return self.y.size + len(self.priors)

    def prior_residual(self, values: dict) -> np.ndarray:
        """The prior rows :math:`(x - x_0)/\\sigma` at fitted ``values`` (module doc)."""
        names = [self.pvec.items[i].name for i, _, _ in self.priors]
        return np.array([(values[n] - mean) / sd for n, (_, mean, sd) in zip(names, self.priors)])

    def _residual(self, model: dict, values: dict, band: bool = True) -> np.ndarray:
        """The weighted residual of sensor-side ``model`` channels: the channels (band-limited if
        ``band``), then the priors."""
        r = (self._stack(model) - self.y) * self.w
        return np.concatenate([self.band_limit(r) if band else r, self.prior_residual(values)])

    def angles(self, values: dict) -> np.ndarray:
        """Crank angles [rad] of the samples at fitted ``values``."""
        if self.data.crank_angle is not None and PHASE not in values:
            return self.data.crank_angle
        return self.omega * (self.data.time - self.data.time[0]) + values.get(PHASE, 0.0)

    def _fold(self, values):
        if self._fixed_fold is not None:
            return self._fixed_fold
        return fold(self.angles(values), self.omega)

    @staticmethod
    def observed(raw: dict, values: dict, inv: np.ndarray) -> dict:
        """What the sensor reports of simulated channels ``raw`` (on the folded grid): gain and bias applied."""
        return {c: values.get(GAIN_PREFIX + c, 1.0) * v[inv] + values.get(BIAS_PREFIX + c, 0.0)
                for c, v in raw.items()}

    def model_channels(self, u, rates: bool = False) -> tuple[dict, object]:
        """Simulated channels (gain and bias included) on the samples at ``u``, and their time
        derivatives (gain included): a dict with ``rates``, else a callable computing that dict
        from the run's states (no new integration). Raises on failure."""
        values = self.pvec.values(u)
        pset = self.pvec.parameter_set(values)
        grid, inv = self._fold(values)
        t0 = time.perf_counter()
        try:
            out = self.sim.simulate(pset, grid, self.channels, rates=rates)
        finally:
            self.counters.simulations += 1
            self.counters.simulation_s += time.perf_counter() - t0
        model = self.observed({c: out.channels[c] for c in self.channels}, values, inv)

        def folded(raw: dict) -> dict:
            return {c: values.get(GAIN_PREFIX + c, 1.0) * raw[c][inv] for c in self.channels}

        return model, (folded(out.rates) if rates else lambda: folded(out.rates_later()))

    def _stack(self, model: dict) -> np.ndarray:
        return np.concatenate([model[c] for c in self.channels])

    def evaluate(self, u, rates: bool = False) -> Evaluation:
        """Residual at ``u`` (cached); a failed simulation gives :data:`FAILED_RESIDUAL`.

        ``rates``: also the model's time derivatives (the phase column). Without, the last
        evaluation keeps the means to compute them from its run's states, which
        :meth:`jacobian` uses at that point (module doc).
        """
        u = np.asarray(u, dtype=float).copy()
        key = u.tobytes()
        rates = bool(rates)
        if key in self._cache and (not rates or self._cache[key].rates is not None or not self._cache[key].ok):
            self._cache.move_to_end(key)
            return self._cache[key]
        try:
            model, rate = self.model_channels(u, rates=rates)
            r = self._residual(model, self.pvec.values(u))
            if not np.all(np.isfinite(r)):
                raise SolverError("the simulation returned NaN/Inf", "check the parameter values")
            ev = Evaluation(u, r, True, model, rate if rates else None)
            if not rates and self.pvec.has_phase:
                self._rates_later = (key, rate)
        except (SolverError, ParameterError) as e:
            ev = self._failed(u, e.message, str(e))
        self.remember(ev)
        return ev

    def _failed(self, u, message: str, error: str | None = None) -> Evaluation:
        """The evaluation of a failed simulation at ``u`` (:data:`FAILED_RESIDUAL`), counted and logged
        (``error``, the recorded text, defaults to ``message``)."""
        error = message if error is None else error
        self.counters.failures += 1
        vals = self.pvec.values(u)
        where = ", ".join(f"{k} = {v:.6g}" for k, v in vals.items())
        log.warning("simulation failed at %s: %s; residual set to %g", where, message, FAILED_RESIDUAL)
        self.counters.failed_points.append({"values": vals, "error": error})
        return Evaluation(u, np.full(self.n_residuals, FAILED_RESIDUAL), False, error=error)

    def residual(self, u) -> np.ndarray:
        """Weighted residual vector (module doc)."""
        return self.evaluate(u).r

    def cost(self, u) -> float:
        """½ Σ r² at ``u``."""
        r = self.residual(u)
        return 0.5 * float(r @ r)

    def full_residual(self, u) -> np.ndarray:
        """The weighted residual at ``u`` over the full band, whatever :meth:`set_lowpass` set (no new simulation)."""
        ev = self.evaluate(u)
        return self._residual(ev.model, self.pvec.values(ev.u), band=False) if ev.ok else ev.r

    def full_cost(self, u) -> float:
        """½ Σ r² over the full band (χ² and model adequacy are judged on it)."""
        r = self.full_residual(u)
        return 0.5 * float(r @ r)

    def forget(self) -> None:
        """Drop the cached evaluations and the kept sensitivity Jacobian (the next call simulates
        again; e.g. to time one)."""
        self._clear_cache()
        self._last_sensitivity_jacobian = (None, None)

    def _clear_cache(self) -> None:
        """Drop the cached evaluations and the last one's rates (settings changed)."""
        self._cache.clear()
        self._rates_later = (None, None)

    def set_warmup(self, revolutions: int) -> None:
        """Simulate ``revolutions`` warm-up revolutions from now on (clears the cache)."""
        self.sim.warmup = int(revolutions)
        self._clear_cache()

    def set_rtol(self, rtol: float) -> None:
        """Simulate at IDAS relative tolerance ``rtol`` from now on (clears the cache)."""
        self.sim.set_rtol(rtol)
        self._clear_cache()

    def periodicity(self, u) -> dict:
        """How much one more warm-up revolution changes the model at ``u``.

        Returns ``{channel: RMS change / noise level}`` (the model is periodic enough when all
        are small); raises like :meth:`model_channels` if a simulation fails.
        """
        base, _ = self.model_channels(u)
        self.sim.warmup += 1
        try:
            more, _ = self.model_channels(u)
        finally:
            self.sim.warmup -= 1
        return {c: float(np.sqrt(np.mean((more[c] - base[c]) ** 2)) / self.sigma[c]) for c in self.channels}

    # ------------------------------------------------------------------ Jacobian
    def jacobian(self, u, physical: bool = True) -> np.ndarray:
        """∂r/∂u (n × p) by the configured method (module doc).

        ``physical=False`` leaves the columns of the model and derived parameters zero: the
        nuisance columns alone cost no simulation beyond the rates (a phase) at ``u``. The last
        sensitivity Jacobian is kept and returned (a copy, not counted again) when it is asked for
        at the same point and settings.
        """
        u = np.asarray(u, dtype=float)
        # the last sensitivity Jacobian is kept: the polish and the covariance ask for it at the same point
        key = (u.tobytes(), physical, self.lowpass_hz, self.sim.warmup, self.sim.rtol,
               np.asarray(self.sim.atol, dtype=float).tobytes(), getattr(self.sim, "sensitivity_extra_warmup", 1))
        if self.jacobian_method == "sensitivities" and self._last_sensitivity_jacobian[0] == key:
            return self._last_sensitivity_jacobian[1].copy()
        t0 = time.perf_counter()
        base = self.evaluate(u)
        J = np.zeros((self.n_residuals, len(self.pvec)))
        if not base.ok:
            log.warning("Jacobian requested at a failed point; returning zeros")
            return J
        values = self.pvec.values(u)
        dxdu = self.pvec.dx_du(u)
        if self.pvec.has_phase and base.rates is None:
            later = self._rates_later[1] if self._rates_later[0] == base.u.tobytes() else None
            try:
                base.rates = later() if later is not None else self.model_channels(u, rates=True)[1]
            except (SolverError, ParameterError) as e:  # simulated a moment ago: should not happen
                log.warning("rates at the Jacobian's point failed (%s); phase column set to zero", e)
                base.rates = {c: np.zeros(self.data.n) for c in self.channels}
        phys = [i for i, it in enumerate(self.pvec.items) if it.kind != "nuisance"] if physical else []
        if phys:
            if self.jacobian_method == "sensitivities":
                J[:, phys] = self.band_limit(self._sensitivity_columns(u, values, phys, dxdu))
            else:
                J[:, phys] = self._fd_columns(u, base, phys)  # differences of band-limited residuals
        n, nd = self.data.n, self.y.size
        for i, it in enumerate(self.pvec.items):
            if it.name == PHASE:
                J[:nd, i] = self._stack(base.rates) / self.omega * self.w * dxdu[i]
            elif it.name.startswith(BIAS_PREFIX):
                c = self.channels.index(it.name[len(BIAS_PREFIX):])
                J[c * n:(c + 1) * n, i] = self.w[c * n:(c + 1) * n] * dxdu[i]
            elif it.name.startswith(GAIN_PREFIX):
                name = it.name[len(GAIN_PREFIX):]
                c = self.channels.index(name)
                raw = (base.model[name] - values.get(BIAS_PREFIX + name, 0.0)) / values[it.name]
                J[c * n:(c + 1) * n, i] = raw * self.w[c * n:(c + 1) * n] * dxdu[i]
        nuisance = [i for i, it in enumerate(self.pvec.items) if it.kind == "nuisance"]
        if nuisance:
            J[:, nuisance] = self.band_limit(J[:, nuisance])
        for k, (i, _, sd) in enumerate(self.priors):  # ∂r_prior/∂u
            J[nd + k, i] = dxdu[i] / sd
        if phys:  # the nuisance columns alone are not counted as a Jacobian
            self.counters.jacobians += 1
        self.counters.jacobian_s += time.perf_counter() - t0
        if self.jacobian_method == "sensitivities":
            self._last_sensitivity_jacobian = (key, J.copy())
        return J

    def _fd_columns(self, u, base: Evaluation, phys) -> np.ndarray:
        """Forward-difference columns of ``phys`` (:func:`~xh_dae.estimation.numerics.forward_jacobian`)."""
        def fun(x):
            v = u.copy()
            v[phys] = x
            ev = self.evaluate(v, rates=False)
            return ev.r, ev.ok

        def many(xs):  # on the workers
            vs = []
            for x in xs:
                v = u.copy()
                v[phys] = x
                vs.append(v)
            return [(ev.r, ev.ok) for ev in self._parallel_residuals(vs)]
        return forward_jacobian(fun, u[phys], base.r, self.fd_step, self.pvec.u_bounds[1][phys],
                                many if self.parallel and len(phys) > 1 else None,
                                [self.pvec.items[i].name for i in phys])

    def _parallel_residuals(self, us) -> list[Evaluation]:
        """Residuals at several ``u`` (no rates), simulated on the workers, one simulation each
        (:meth:`simulate_elsewhere`); a failure of the model there counts as it does in
        :meth:`evaluate`, and a point left to this process is evaluated here."""
        folds = [self._fold(self.pvec.values(v)) for v in us]
        t0 = time.perf_counter()
        outcomes = self.simulate_elsewhere(self.sim, us, [grid for grid, _ in folds], self.channels)
        if outcomes is None:  # no workers after all: here
            return [self.evaluate(v, rates=False) for v in us]
        self.counters.simulation_s += time.perf_counter() - t0
        out = []
        for v, (_, inv), got in zip(us, folds, outcomes):
            if got is None:
                out.append(self.evaluate(v, rates=False))
                continue
            self.counters.simulations += 1
            self.counters.remote_simulations += 1
            channels, message = got
            if message is not None:
                out.append(self._failed(v, message))
                continue
            values = self.pvec.values(v)
            model = self.observed({c: channels[c] for c in self.channels}, values, inv)
            r = self._residual(model, values)
            out.append(Evaluation(v, r, True, model) if np.all(np.isfinite(r)) else
                       self._failed(v, "the simulation returned NaN/Inf"))
        return out

    # ------------------------------------------------------------------ workers
    @property
    def parallel(self) -> bool:
        """Whether simulations and local fits may run on Dask workers (``workers`` ≥ 2; constant
        speed only: a drive, measured or not, is not rebuilt on the workers)."""
        return bool(self.workers and self.workers > 1 and getattr(self.sim, "drive", None) is None)

    def runner(self) -> PointRunner:
        """The :class:`~xh_dae.parallel.PointRunner` of this problem's workers (started on first use)."""
        if self._runner is None:  # the workers' linear algebra must round as this process's (PointRunner)
            self._runner = PointRunner(workers=self.workers, blas_threads="inherited")
        return self._runner

    def on_workers(self, fn, items) -> list | None:
        """``fn`` over ``items`` on the workers (:meth:`~xh_dae.parallel.PointRunner.map`), or None
        when that fails as a whole (the cluster does not start, the items cannot be sent; a failed
        item is a failed :class:`~xh_dae.parallel.PointResult` instead): then this problem runs
        serially from now on (logged, and ``counters.remote_simulations`` stops growing), and the
        caller does the work here."""
        try:
            return self.runner().map(fn, items)
        except Exception as e:  # noqa: BLE001 - whatever stopped the cluster, the fit can go on here
            log.warning("could not run on %s Dask workers (%s: %s); the fit goes on in this process",
                        self.workers, type(e).__name__, e)
            self.close()
            self.workers = None
            return None

    def simulate_elsewhere(self, sim: Simulator, us, times, channels) -> list | None:
        """Simulations at the fitted coordinates ``us`` by a simulator configured like ``sim``, on the workers.

        ``times`` is one grid for all points or one per point. Returns per point ``(channels,
        None)``, ``(None, message)`` when the model failed there
        (:func:`~xh_dae.estimation.simulate.simulate_point`), or None when the point is left to
        the caller's own process: its parameter set is invalid (it fails here as it would
        there, and is counted as the caller counts it) or the workers failed it for another
        reason (a lost worker; logged). The caller counts the simulations. None as a whole when
        the workers could not be used (:meth:`on_workers`).
        """
        settings = sim.worker_settings()
        per_point = isinstance(times, (list, tuple))
        outcomes: list = [None] * len(us)
        items, where = [], []
        for k, v in enumerate(us):
            try:
                pset = self.pvec.parameter_set(self.pvec.values(v))
            except ParameterError:
                continue
            items.append((settings, pset, times[k] if per_point else times, tuple(channels)))
            where.append(k)
        results = self.on_workers(simulate_point, items) if items else []
        if results is None:
            return None
        for k, pr in zip(where, results):
            if pr.ok:
                outcomes[k] = pr.value
            else:
                log.warning("a simulation on a Dask worker failed (%s); simulating it here", pr.error)
        return outcomes

    def replica(self) -> dict:
        """What :meth:`from_replica` needs to rebuild this problem in another process (picklable):
        the data, the fitted parameters, the simulator's settings, the noise levels, the Jacobian
        method and step, the band limit."""
        return {"data": self.data, "pvec": self.pvec, "simulator": self.sim.worker_settings(),
                "sigma": dict(self.sigma), "jacobian": self.jacobian_method, "fd_step": self.fd_step,
                "lowpass_hz": self.lowpass_hz}

    @classmethod
    def from_replica(cls, spec: dict) -> Problem:
        """The problem :meth:`replica` describes (serial finite differences; the simulator is the
        process's cached one for those settings, :func:`~xh_dae.estimation.simulate.worker_simulator`)."""
        sim = worker_simulator(spec["simulator"], spec["pvec"].params)
        problem = cls(spec["data"], spec["pvec"], sim, sigma=spec["sigma"], jacobian=spec["jacobian"],
                      fd_step=spec["fd_step"])
        problem.set_lowpass(spec["lowpass_hz"])
        return problem

    def add_counters(self, other: Counters) -> None:
        """Count the work of a replica (:meth:`from_replica`) as this problem's: its simulations,
        sensitivity solves, Jacobians and failures (its times were spent elsewhere)."""
        self.counters.simulations += other.simulations
        self.counters.remote_simulations += other.simulations
        self.counters.sensitivity_solves += other.sensitivity_solves
        self.counters.jacobians += other.jacobians
        self.counters.secant_updates += other.secant_updates
        self.counters.failures += other.failures
        self.counters.failed_points.extend(other.failed_points)

    def remember(self, ev: Evaluation) -> None:
        """Put an evaluation into the cache (the last 16 are kept): this process's, or one made
        elsewhere under the same settings (a replica's)."""
        self._cache[np.asarray(ev.u, dtype=float).tobytes()] = ev
        if len(self._cache) > 16:
            self._cache.popitem(last=False)

    def _sensitivity_columns(self, u, values, phys, dxdu) -> np.ndarray:
        """Columns from IDAS forward sensitivities, chained to the fitted parameters."""
        wrt: list[str] = []
        chain: list[list[tuple[int, float]]] = []  # per fitted param: (wrt index, factor)
        pset = self.pvec.parameter_set(values)

        def idx(name):
            if name not in wrt:
                wrt.append(name)
            return wrt.index(name)

        for i in phys:
            it = self.pvec.items[i]
            if it.kind == "derived":
                dv = DERIVED[it.name]
                x = values[it.name]
                h = 1e-6 * x  # d(target)/d(value): linear maps are exact with any step
                factor = (dv.to_target(x + h, pset) - dv.to_target(x - h, pset)) / (2 * h)
                chain.append([(idx(dv.target), factor)])
            else:
                links = [(idx(it.name), 1.0)]
                if it.name == "reciprocating_mass" and self.pvec.tie_crosshead:
                    links.append((idx("crosshead_mass"), 1.0))
                chain.append(links)
        grid, inv = self._fold(values)
        t0 = time.perf_counter()
        try:
            out = self.sim.simulate_with_sensitivities(pset, grid, self.channels, tuple(wrt))
        finally:
            self.counters.sensitivity_solves += 1
            self.counters.simulation_s += time.perf_counter() - t0
        cols = np.zeros((self.n_residuals, len(phys)))
        for k, (i, links) in enumerate(zip(phys, chain)):
            col = np.concatenate([values.get(GAIN_PREFIX + c, 1.0) * sum(out.sensitivities[c][:, j] * f
                                                                         for j, f in links)[inv]
                                  for c in self.channels])
            cols[:self.y.size, k] = col * self.w * dxdu[i]
        return cols

    def close(self) -> None:
        """Stop the Dask cluster of parallel finite differences, if one was started."""
        if self._runner is not None:
            self._runner.close()
            self._runner = None
