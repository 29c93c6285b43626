r"""Model accelerations at arbitrary sample times: the compressor DAE after a warm-up.

The DAE (contact guide, ``rod_modes`` Rayleigh–Ritz functions) starts on the quasi-static
solution at θ = 0 (:func:`~xh_dae.models.compressor_dae.quasi_static_start`) and is integrated
by IDAS over ``warmup`` revolutions — the start-up transient of the rod and the contacts decays
in about one — and then over the reported revolution, with output times only there. All of it is
one IDAS call of :meth:`~xh_dae.solvers.MechanismDAE.solve` (parameters are inputs of the one
built, compiled model: a new parameter value neither rebuilds nor recompiles).

Folding. The steady state is periodic with the revolution (the DAE's periodicity check,
``summary()["periodicity_y3_m"]``, is ≈ 4e-10 m after one warm-up revolution at rtol 1e-8), so
a sample at crank angle θ is simulated at :math:`t = (\theta \bmod 2\pi)/\omega` within the
reported revolution: data covering many revolutions cost one simulated revolution.

Rates. For the derivative with respect to a phase shift the time derivative of the
accelerations is needed; it follows from the algebraic equations
:math:`0 = g(t, x, z, p)` of the index-1 DAE (accelerations are algebraic states ``z``):

.. math::

    \frac{\partial g}{\partial z}\,\dot z = -\Bigl(\frac{\partial g}{\partial t}
        + \frac{\partial g}{\partial x}\,\dot x\Bigr), \qquad \dot x = f(t, x, z, p),

evaluated exactly at every output time
(:meth:`~xh_dae.solvers.MechanismDAE.algebraic_rates`, compiled with the model), from the run's
states: :attr:`SimOutput.rates_later` computes them after the run, for the one evaluation
whose Jacobian needs them.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SolverError
from ..models.compressor_dae import compressor_dae, parameter_values, quasi_static_start, structure_of
from ..models.tolerances import absolute_tolerances
from ..physics.kinematics import crank_speed
from ..solvers import SensitivityDAE
from .dataset import MODEL_CHANNELS

log = logging.getLogger(__name__)

#: IDAS relative tolerance of a fit (with the scaled absolute tolerances of
#: :mod:`~xh_dae.models.tolerances`). Measured against rtol 1e-10 after four warm-up revolutions,
#: one revolution at 10 kHz: the vertical acceleration's RMS error is 7.6e-4 m/s² on the default
#: machine, 1.2e-2 at d = 0.4 mm, 150 kg, E = 1.2e11 Pa and 8.6e-3 at d = 0.8 mm, 25 kg — at most
#: 0.05 of the noise at 1 % noise (0.2 m/s²) — in 0.05-0.07 s per simulation (two revolutions).
#: rtol 1e-7 was 1.3x faster but 0.13 m/s² off for the light crosshead; 1e-6 0.34 m/s².
DEFAULT_RTOL = 1e-8
DEFAULT_WARMUP = 1
DEFAULT_ROD_MODES = 4


@dataclass
class SimOutput:
    """Model channels at the requested times.

    Attributes
    ----------
    channels : dict of str to ndarray
        Model column label -> acceleration [m/s²].
    rates : dict of str to ndarray or None
        Label -> time derivative [m/s³] (``rates=True``).
    sensitivities : dict of str to ndarray (n, k) or None
        Label -> derivative with respect to the ``wrt`` parameters.
    rates_later : callable or None
        ``rates_later()`` -> the ``rates`` of this run, computed from its states without a new
        integration (:meth:`Simulator.simulate`: asked for only where needed).
    stats : dict
        ``wall_s``, ``nsteps``.
    outputs : dict of str to ndarray
        Further model outputs asked for by name (e.g. ``"p_he"`` [Pa]).
    """

    channels: dict
    rates: dict | None = None
    sensitivities: dict | None = None
    stats: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    rates_later: object = None


@dataclass
class _Run:
    """What one DAE run starts from: output grid [s], initial state, parameter values."""

    omega: float
    period: float
    grid: np.ndarray
    initial: object
    values: dict



def fold(theta: np.ndarray, omega: float, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Crank angles -> (strictly increasing times in one revolution, index back to the samples).

    ``t = (θ mod 2π)/ω``; samples whose folded times differ by less than ``tol`` of a
    revolution (the same angle in different revolutions, up to round-off) share one output time,
    so that the grid stays strictly increasing after the warm-up time is added to it.
    """
    period = 2 * math.pi / omega
    t = np.mod(np.asarray(theta, dtype=float), 2 * math.pi) / omega
    order = np.argsort(t, kind="stable")
    ts = t[order]
    new = np.diff(ts) > tol * period
    group = np.concatenate([[0], np.cumsum(new)])
    grid = ts[np.concatenate([[True], new])]
    inverse = np.empty(t.size, dtype=int)
    inverse[order] = group
    return grid, inverse


class Simulator:
    """Accelerations of the contact-guide compressor DAE at given times (module doc).

    Parameters
    ----------
    params
        Parameter set fixing the structure (switches) of the model.
    rod_modes
        Rayleigh–Ritz functions of the rod (default 4, as ``xh-sim``).
    rtol, atol
        IDAS tolerances. ``atol="scaled"`` (default): every state its own absolute tolerance
        ``rtol`` × its characteristic scale (:mod:`~xh_dae.models.tolerances`), computed once
        from ``params`` so that the residual is a smooth function of the fitted parameters; a
        number is one absolute tolerance for all. The default rtol is chosen by measurement
        (see ``DEFAULT_RTOL``).
    warmup
        Revolutions before the reported one (default 1: the reported revolution then differs
        from the next by 6e-4 m/s² RMS; with none the start-up transient is 7 m/s² RMS).
    linear_solver
        IDAS linear solver (``"qr"`` was faster than ``"csparse"`` on this model).
    compiled
        Compiled C code (cached on disk) when possible.
    guide
        ``"contact"`` (the fit's model) or ``"bilateral"``.
    drive
        A :class:`~xh_dae.physics.drive.SpeedProfile` (``xh-synth --speed-variation``), or None
        for the constant speed of ``speed_rpm`` (the fit's model). With a profile, times are the
        DAE's own (no folding makes sense: the motion is not periodic in one revolution).
    """

    def __init__(self, params, rod_modes: int = DEFAULT_ROD_MODES, rtol: float = DEFAULT_RTOL,
                 atol="scaled", warmup: int = DEFAULT_WARMUP,
                 linear_solver: str | None = "qr", compiled="auto", guide: str = "contact", drive=None):
        self.structure = structure_of(params, guide, rod_modes, drive=drive)
        self.dae = compressor_dae(params, guide, rod_modes, drive=drive)
        self.drive = self.structure.drive
        #: a measured drive (:class:`~xh_dae.physics.drive.SplineDrive`): times are record times
        self.absolute_time = bool(getattr(self.drive, "absolute_time", False))
        self.rod_modes, self.guide = int(rod_modes), guide
        self.rtol = float(rtol)
        if isinstance(atol, str):
            self.atol = absolute_tolerances(params, self.dae, self.rtol)
            self.atol_label = "scaled"
        else:
            self.atol = self.atol_label = float(atol)
        self.warmup = int(warmup)
        self.linear_solver = linear_solver
        self.compiled = compiled
        names = self.dae.coordinate_names
        self._coord = {label: names.index(coord) for label, (_, coord) in MODEL_CHANNELS.items()}
        self._sens: dict[tuple, object] = {}
        #: extra warm-up revolutions of :meth:`simulate_with_sensitivities`
        self.sensitivity_extra_warmup = 1

    def set_rtol(self, rtol: float) -> None:
        """Simulate at relative tolerance ``rtol`` from now on; the absolute tolerances scale with it.

        Parameters
        ----------
        rtol
            The new IDAS relative tolerance (the compiled model is the same: no recompilation).
        """
        rtol = float(rtol)
        if not 0 < rtol < 1:
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        factor = rtol / self.rtol
        self.atol = self.atol * factor
        if not isinstance(self.atol_label, str):
            self.atol_label = self.atol
        self.rtol = rtol

    def settings(self) -> dict:
        """What the simulations are run with (for ``fit.json``)."""
        out = {"model": "dae", "guide": self.guide, "rod_modes": self.rod_modes, "rtol": self.rtol,
               "atol": self.atol_label, "warmup_revolutions": self.warmup,
               "linear_solver": self.linear_solver, "compiled": self.compiled}
        if self.drive is not None:
            out["drive"] = self.drive.to_dict()
        return out

    def crank_angle(self, pset, dae_times):
        """The drive's crank angle θ_d [rad] at DAE times ``dae_times`` [s] (warm-up included; for a
        measured drive, record times)."""
        omega = crank_speed(pset)
        t = np.asarray(dae_times, dtype=float)
        return self.drive.angle(t, omega) if self.drive is not None else omega * t

    def worker_settings(self) -> dict:
        """:meth:`settings` with the absolute tolerances as they are (per state) and the model's
        structure, for :func:`worker_simulator` to rebuild this simulator in another process."""
        out = dict(self.settings())
        out["atol"] = np.asarray(self.atol, dtype=float)
        out["structure"] = self.structure
        return out

    def prepare(self) -> bool:
        """Compile (or load from the disk cache) the model's code; True if compiled."""
        return bool(self.dae.oracle(self.compiled)[1])

    def _options(self) -> dict:
        opts = {"rtol": self.rtol, "atol": self.atol, "compiled": self.compiled}
        if self.linear_solver:
            opts["linear_solver"] = self.linear_solver
        return opts

    def _setup(self, pset, times, extra: int = 0):
        """DAE output grid, initial state and parameter values of a run over ``times``."""
        omega = crank_speed(pset)
        period = 2 * math.pi / omega
        t = np.asarray(times, dtype=float)
        warm = (self.warmup + extra) * period
        values = parameter_values(pset)
        if not self.absolute_time:
            return _Run(omega, period, warm + t, quasi_static_start(pset, self.structure), values)
        # a measured drive: ``times`` are record times; the run starts ``warm`` before the first
        # one, on the quasi-static solution at the drive's angle and speed there
        start = float(t[0]) - warm
        values["drive_time"] = start
        at_start = pset.updated(speed_rpm=float(self.drive.speed(start)) * 30 / math.pi)
        ini = quasi_static_start(at_start, self.structure, float(self.drive.angle(start)))
        return _Run(omega, period, t - start, ini, values)

    def simulate(self, pset, times, channels, rates: bool = False, outputs=()) -> SimOutput:
        """Channels at ``times`` [s] counted from the start of the reported revolution.

        Parameters
        ----------
        pset
            :class:`~xh_dae.parameters.ParameterSet` to simulate.
        times
            Strictly increasing times ≥ 0 (may extend over several revolutions: then those
            revolutions are simulated as they are, without folding); with a measured drive
            (:class:`~xh_dae.physics.drive.SplineDrive`) record times, the run starting
            ``warmup`` mean periods before the first.
        channels
            Model column labels (``"a_y3 [m/s^2]"``, ``"a3 [m/s^2]"``).
        rates
            Also return the time derivatives (module doc).
        outputs
            Names of further model outputs to return at ``times`` (e.g. ``"p_he"``, ``"p_ce"``).

        Raises
        ------
        SolverError, ParameterError
            When the simulation fails (the caller decides what a failure means).
        """
        run = self._setup(pset, times)
        grid, ini, values = run.grid, run.initial, run.values
        origin = values.get("drive_time", 0.0)
        wall = time.perf_counter()
        sol = self.dae.solve(grid, ini.q, ini.v, values, t0=0.0, fixed=("theta",),
                             crank_angle_deg=lambda tt: math.degrees(math.fmod(float(
                                 self.crank_angle(pset, tt + origin)), 2 * math.pi)),
                             **self._options())
        out = {ch: sol.a[:, self._coord[ch]].copy() for ch in channels}
        stats = {"wall_s": time.perf_counter() - wall, "nsteps": int(sol.stats.get("nsteps", 0)),
                 "compiled": bool(sol.stats.get("compiled"))}
        later = functools.partial(self._rates, grid, np.concatenate([sol.q, sol.v, sol.aux], axis=1).T,
                                  np.concatenate([sol.a, sol.lam], axis=1).T,
                                  self.dae.parameter_vector(values), tuple(channels))
        return SimOutput(out, later() if rates else None, None, stats,
                         {k: np.asarray(sol[k]).copy() for k in outputs}, rates_later=later)

    def _rates(self, grid, X, Z, pv, channels) -> dict:
        """Label -> time derivative of the channel [m/s³] from a run's states (module doc)."""
        zd = self.dae.algebraic_rates(grid, X, Z, pv, compiled=None if self.compiled else False)
        return {ch: zd[self._coord[ch]].copy() for ch in channels}

    def sensitivity_dae(self, wrt: tuple[str, ...]):
        """The :class:`~xh_dae.solvers.SensitivityDAE` for model parameters ``wrt`` (cached)."""
        if wrt not in self._sens:
            self._sens[wrt] = SensitivityDAE(self.dae, list(wrt))
        return self._sens[wrt]

    def simulate_with_sensitivities(self, pset, times, channels, wrt: tuple[str, ...]) -> SimOutput:
        """Like :meth:`simulate`, plus IDAS forward sensitivities w.r.t. model parameters ``wrt``.

        The initial state (quasi-static start) is held fixed in the sensitivity equations; its
        dependence on the parameters decays with the start-up transient during the warm-up, but
        more slowly than the transient of the state itself: after one warm-up revolution the
        columns were up to 11 % off central differences at d = 0.36 mm, 56 kg, E·I = 77 560 N m²
        (0.7 % after two). So the sensitivities are integrated over
        :attr:`sensitivity_extra_warmup` (1) more revolution than :meth:`simulate` — the same
        periodic revolution, one later.
        """
        run = self._setup(pset, times, self.sensitivity_extra_warmup)
        grid, ini = run.grid, run.initial
        S = self.sensitivity_dae(tuple(wrt))
        opts = self._options()  # per-state atol: SensitivityDAE gives each sensitivity column its state's
        wall = time.perf_counter()
        sol, sens = S.solve(grid, ini.q, ini.v, run.values, t0=0.0, fixed=("theta",), **opts)
        out = {ch: sol.a[:, self._coord[ch]].copy() for ch in channels}
        jac = {ch: sens.a[:, self._coord[ch], :].copy() for ch in channels}
        stats = {"wall_s": time.perf_counter() - wall, "nsteps": int(sol.stats.get("nsteps", 0)),
                 "compiled": bool(sol.stats.get("compiled"))}
        return SimOutput(out, None, jac, stats)


#: this process's simulators of :func:`worker_simulator`, by settings and model structure (the last 8)
_WORKER_SIMULATORS: dict = {}


def worker_simulator(settings: dict, pset) -> Simulator:
    """A :class:`Simulator` for ``pset`` configured by ``settings`` (:meth:`Simulator.worker_settings`).

    Built once per process for each model structure and settings (built, compiled code loaded)
    and reused, so its callers must not change it (its tolerances, warm-up). Raises ValueError
    when the settings name a drive (constant speed only) or when ``pset`` does not give the
    settings' model structure (the simulator there was built from another parameter set).
    """
    if "drive" in settings:
        raise ValueError("worker_simulator builds constant-speed simulators only (the settings name a drive)")
    atol = settings["atol"]
    structure = settings["structure"]
    key = (tuple(sorted((k, str(v)) for k, v in settings.items() if k not in ("atol", "structure"))),
           np.asarray(atol, dtype=float).tobytes(), structure)
    sim = _WORKER_SIMULATORS.get(key)
    if sim is None:
        sim = Simulator(pset, rod_modes=settings["rod_modes"], rtol=settings["rtol"],
                        atol=float(atol) if np.ndim(atol) == 0 else "scaled",
                        warmup=settings["warmup_revolutions"], linear_solver=settings["linear_solver"],
                        compiled=settings["compiled"], guide=settings["guide"])
        if sim.structure != structure:
            raise ValueError("the parameter set gives another model structure than the simulator's")
        if np.ndim(atol):
            sim.atol = np.asarray(atol, dtype=float)
        if len(_WORKER_SIMULATORS) >= 8:
            _WORKER_SIMULATORS.pop(next(iter(_WORKER_SIMULATORS)))
        _WORKER_SIMULATORS[key] = sim
    return sim


def simulate_point(item):
    """Dask point function: ``(settings, pset, times, channels)`` -> ``(channels, None)``, or
    ``(None, message)`` when the model fails (:class:`~xh_dae.errors.SolverError`,
    :class:`~xh_dae.errors.ParameterError`: what :meth:`Problem.evaluate
    <xh_dae.estimation.problem.Problem.evaluate>` counts as a failed simulation). Any other
    error fails the point, and the caller redoes it in its own process."""
    settings, pset, times, channels = item
    sim = worker_simulator(settings, pset)
    try:
        return sim.simulate(pset, times, list(channels)).channels, None
    except (SolverError, ParameterError) as e:
        return None, e.message
