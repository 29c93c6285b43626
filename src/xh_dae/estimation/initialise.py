r"""Robust starting values: a seeded scan and a coarse-to-fine continuation on smoothed signals.

Why. The vertical acceleration is dominated by short impact spikes whose crank angles move with
the subsidence and the mass (about 0.1° per µm of d on the default machine): with spikes a
degree wide, the raw least-squares cost has a basin of only ±3 µm in d and ±1 kg in mass around
the truth and is flat, with many shallow local minima, elsewhere (measured: ``reports/estimation``
and the module's tests). A local optimiser started more than a few per cent away stalls.

What. The initialisation compares *smoothed* signals, whose cost has wide basins, and narrows the
smoothing in steps (continuation), each step started from the previous one's optimum:

1. Representation. Measured samples are put into ``points`` bins of crank angle (0.5° by
   default) over one revolution (all recorded revolutions folded), their mean removed (a
   periodic acceleration has zero mean, so this also removes a sensor bias); the model is
   simulated at the bin centres after one warm-up revolution, with a looser tolerance (rtol 1e-6:
   at most 0.34 m/s² RMS off, 0.02-0.04 s per simulation) than the final fit (rtol 1e-8). A
   keyphasor record's model is driven by the measured crank angle, as in the fit: it is simulated
   at the samples' own times over the window and binned like the data (at constant speed one
   folded revolution would miss the inertia changes of a ±2 % speed swing).
2. Features at width *w* (a circular Gaussian kernel of standard deviation *w* degrees, applied
   by FFT; for the data as a Nadaraya–Watson average of the binned samples): the smoothed signal
   :math:`S_w y` and its noise-corrected envelope :math:`E_w y = \sqrt{\max(S_w y^2 - \sigma^2, 0)}`.
   Envelopes make spikes that are close but not aligned overlap, which is what widens the basins;
   the smoothed signal keeps the sign (flight phases).
3. Phase. Without a crank-angle column the phase is profiled out: for every model evaluation the
   circular cross-correlation of model and data features (FFT) gives the best shift, refined to a
   fraction of a bin by a parabola and applied to the model as an exact Fourier shift.
4. Seeded scan (multistart). What sets the impact timing is, to first order, the mass and the
   rod preload :math:`P = d\,EI` (the quasi-static guide force is
   :math:`F_n \approx (m\ddot x_3 + F_h)\tan\varphi - 3 d EI/L^3`). The scan covers a grid of
   P (through the allowed (d, EI) box: d moves at the initial EI, then EI at d's bound) × the
   mass (log scale), 7 × 4 by default plus the initial guess, with the widest smoothing; the
   ``starts`` best grid points that are local minima of the grid go on.
5. Refinement at the widest width (:func:`~xh_dae.estimation.numerics.broyden_lm`: bounded
   Levenberg–Marquardt with Broyden-updated forward differences, one simulation per iteration
   instead of p + 1: each evaluation is a simulation and the raw fit, not this step, sets the
   precision), which settles P and m.
6. Valley scan. At fixed P and m, d and EI separately are weakly determined (they act mainly
   through their product; d alone through the conrod angle and EI alone through the rod's
   natural frequencies, whose ringing after impacts makes the cost rippled along the valley).
   ``valley`` points along d·EI = P at the widest width pick the best ``valley_starts``, which
   are refined again. In the thorough pass the valley scan is *profiled*: at each of its points
   (d held) the other parameters are re-fitted in a few simulations, because the cost's valley
   is not exactly d·EI = const and a fixed-P scan can miss the truth by a few per cent of P.
7. Continuation through the narrower widths (2° by default), each started from the previous
   optimum; the result, with its phase, starts the fit on the raw samples.

The optimiser (:mod:`~xh_dae.estimation.optimiser`) takes these starts best first and stops at
the first whose fit explains the data (reduced χ² ≤ ``accept_chi2``); if none does, a thorough
pass (:meth:`InitOptions.thorough`: a 21 × 11 scan at 0.25° bins with five starts, whose refined points join the
first pass's, profiled valley scans of 30 points, widths 9°, 3°, 1°) supplies more.

This is a seeded multistart on a smoothed cost rather than an inversion of the quasi-static
jump-angle map (:mod:`xh_dae.analysis.jumps`): the dynamic lift-off angles differ from the
quasi-static ones by 2–9° on the default machine (rod dynamics, contact compliance), and the
impact angles that dominate the signal also depend on the flight time across the clearance,
which the quasi-static model does not have.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, SolverError, UsageError
from ..physics.rod import bending_stiffness, second_moment
from .numerics import broyden_lm
from .parameters import PHASE
from .problem import Problem
from .simulate import Simulator

log = logging.getLogger(__name__)

TIMING_PARAMETERS = ("subsidence", "reciprocating_mass", "crosshead_mass")
_FAILED = 1e3
#: :func:`~xh_dae.estimation.numerics.broyden_lm` settings of the refinements: forward-difference
#: step 1e-3 of the unit box (the smoothed costs are smooth on that scale), stop at a relative decrease
#: of 1e-4 or a step of 1e-4 in u (far below the basins' width: the raw fit finishes the job)
LM_SETTINGS = {"fd_step": 1e-3, "rtol": 1e-4, "xtol": 1e-4}


@dataclass
class InitOptions:
    """Settings of the initialisation (module doc).

    Attributes
    ----------
    enabled
        Run it (``False``: the fit starts from the initial values).
    points
        Crank-angle bins per revolution.
    widths_deg
        Smoothing widths of the continuation, widest first [deg].
    scan
        Grid points per timing parameter (subsidence, mass).
    restitutions
        Values of the restitution the scan also covers when it is fitted (a contact nuisance):
        the number and spacing of the bounces after each impact shape the smoothed envelope
        more than any other contact detail, so a scan at one wrong restitution picks a wrong
        rod preload to make up for them.
    stiffness_factors
        Multiples of the initial contact stiffness the scan covers when it is fitted.
    starts
        Scan candidates that start a continuation.
    rtol
        IDAS relative tolerance of the initialisation's simulations.
    max_evaluations
        Simulations per refinement (:func:`broyden_lm`).
    valley, valley_starts
        Points of the scan along the rod-preload valley, and how many of them start a
        continuation. Two, because the truth can be the second valley pick of the best scan
        minimum rather than another scan minimum: with one, the fast pass's second start came from
        another minimum and a same-model record was fitted in a wrong basin (history:
        ``reports/estimation/mismatch/discussion.md``).
    profile, profile_evaluations
        Profile the valley scan: at every valley point re-fit the other parameters (d held) with
        this many simulations, so that a valley that is not exactly d·E·I = const is followed.
    """

    enabled: bool = True
    points: int = 720
    widths_deg: tuple = (9.0, 2.0)
    scan: tuple = (7, 4)
    restitutions: tuple = (0.3, 0.5, 0.8)
    stiffness_factors: tuple = (0.3, 1.0, 3.0)
    starts: int = 2
    rtol: float = 1e-6
    max_evaluations: int = 12
    valley: int = 12
    valley_starts: int = 2
    profile: bool = False
    profile_evaluations: int = 6

    @classmethod
    def thorough(cls) -> InitOptions:
        """Settings of the second, more thorough pass (used when the first finds no fit that
        explains the data): finer grids, three widths, more starts."""
        # a 21 x 11 scan, 5 starts and 30 profiled valley points: a coarser pass (11 x 6, 3, 10) missed
        # basins at 5 % noise in the recovery study; the cost stays bounded because the pass stops at
        # the first start that explains the data (reports/estimation/discussion.md)
        return cls(points=1440, widths_deg=(9.0, 3.0, 1.0), scan=(21, 11), starts=5, max_evaluations=16,
                   valley=30, valley_starts=2, profile=True)

    def validate(self) -> None:
        if self.points < 90:
            raise UsageError(f"initialisation points {self.points} < 90", "use e.g. 1440")
        if not self.widths_deg or any(w <= 0 for w in self.widths_deg):
            raise UsageError("smoothing widths must be positive", "e.g. 9,3,1 degrees")
        if any(s < 1 for s in self.scan) or self.starts < 1:
            raise UsageError("scan sizes and starts must be >= 1", "e.g. --scan 9x5")


def _gauss(n_freq: np.ndarray, width_rad: float) -> np.ndarray:
    return np.exp(-0.5 * (n_freq * width_rad) ** 2)


class Smoothed:
    """Smoothed features of the data and the model on a uniform crank-angle grid (module doc)."""

    def __init__(self, problem: Problem, options: InitOptions):
        self.p = problem
        self.opt = options
        M = int(options.points)
        self.M = M
        self.theta = 2 * math.pi * np.arange(M) / M
        self.freq = np.fft.fftfreq(M, d=1.0 / M)  # integer harmonics
        data = problem.data
        if data.crank_angle is not None and not problem.pvec.has_phase:
            psi = data.crank_angle
            self.known_phase = True
        else:
            psi = problem.omega * (data.time - data.time[0])
            self.known_phase = False
        k = np.floor(np.mod(psi, 2 * math.pi) / (2 * math.pi) * M + 0.5).astype(int) % M
        self.k = k
        self.count = np.bincount(k, minlength=M).astype(float)
        self.channels = problem.channels
        self.sigma = problem.sigma
        self._sum = {}
        self._sum2 = {}
        self.mean = {}
        for c in self.channels:
            y = data.channels[c]
            self.mean[c] = float(np.mean(y))
            y = y - self.mean[c]
            self._sum[c] = np.bincount(k, weights=y, minlength=M)
            self._sum2[c] = np.bincount(k, weights=y * y, minlength=M)
        self._data_cache: dict[float, dict] = {}

    def binned(self, y: np.ndarray) -> np.ndarray:
        """Samples ``y`` (one per data sample) as their mean per crank-angle bin; a bin without
        samples is interpolated periodically from its neighbours."""
        filled = self.count > 0
        mean = np.bincount(self.k, weights=np.asarray(y, dtype=float), minlength=self.M)[filled] / self.count[filled]
        return np.interp(self.theta, self.theta[filled], mean, period=2 * math.pi)

    def _smooth(self, x: np.ndarray, w: float) -> np.ndarray:
        return np.fft.ifft(np.fft.fft(x) * _gauss(self.freq, w)).real

    def data_features(self, w_deg: float) -> dict:
        if w_deg not in self._data_cache:
            w = math.radians(w_deg)
            cnt = np.maximum(self._smooth(self.count, w), 1e-12)
            out = {}
            for c in self.channels:
                s = self._smooth(self._sum[c], w) / cnt
                e2 = self._smooth(self._sum2[c], w) / cnt - self.sigma[c] ** 2
                out[c] = (s, np.sqrt(np.maximum(e2, 0.0)))
            self._data_cache[w_deg] = out
        return self._data_cache[w_deg]

    def model_features(self, model: dict, w_deg: float) -> dict:
        w = math.radians(w_deg)
        out = {}
        for c in self.channels:
            m = model[c] - np.mean(model[c])
            s = self._smooth(m, w)
            e = np.sqrt(np.maximum(self._smooth(m * m, w), 0.0))
            out[c] = (s, e)
        return out

    def _shift(self, x: np.ndarray, phi: float) -> np.ndarray:
        """x(θ + φ) for a smooth periodic sample x on the grid (exact Fourier shift)."""
        return np.fft.ifft(np.fft.fft(x) * np.exp(1j * self.freq * phi)).real

    def best_phase(self, mf: dict, df: dict) -> float:
        """Shift φ maximising the weighted cross-correlation of model(θ + φ) with the data."""
        corr = np.zeros(self.M)
        for c in self.channels:
            wgt = 1.0 / self.sigma[c] ** 2
            for a, b in zip(mf[c], df[c]):
                corr += wgt * np.fft.ifft(np.fft.fft(a) * np.conj(np.fft.fft(b))).real
        s = int(np.argmax(corr))
        y0, y1, y2 = corr[(s - 1) % self.M], corr[s], corr[(s + 1) % self.M]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        return (s + frac) * 2 * math.pi / self.M

    def residual(self, model: dict, w_deg: float, phase: float | None = None
                 ) -> tuple[np.ndarray, float]:
        """Feature residual at width ``w_deg`` and the phase used (profiled if unknown)."""
        mf = self.model_features(model, w_deg)
        dfe = self.data_features(w_deg)
        if self.known_phase:
            phi = 0.0
        else:
            phi = self.best_phase(mf, dfe) if phase is None else phase
        parts = []
        for c in self.channels:
            for a, b in zip(mf[c], dfe[c]):
                a = self._shift(a, phi) if phi else a
                parts.append((a - b) / self.sigma[c])
        return np.concatenate(parts) / math.sqrt(self.M), phi


class Initialiser:
    """Starting values for :class:`~xh_dae.estimation.problem.Problem` (module doc)."""

    def __init__(self, problem: Problem, options: InitOptions | None = None):
        self.p = problem
        self.opt = options or InitOptions()
        self.opt.validate()
        sim = problem.sim
        #: a measured drive (keyphasor record): the model runs at the samples' own times with the
        #: record's speed changes and is binned like the data, not simulated on one folded revolution
        self.measured = bool(getattr(sim, "absolute_time", False))
        self.sim = Simulator(problem.pvec.params, rod_modes=sim.rod_modes, rtol=self.opt.rtol,
                             warmup=sim.warmup, linear_solver=sim.linear_solver,
                             compiled=sim.compiled, guide=sim.guide,
                             drive=sim.drive if self.measured else None)
        self.feat = Smoothed(problem, self.opt)
        pvec = problem.pvec
        self.phys = [i for i, it in enumerate(pvec.items) if it.kind != "nuisance"]
        self.simulations = 0
        self.failures = 0
        self._scan_points = 0
        self._cache: dict[bytes, dict | None] = {}
        self.grid_t = (np.asarray(problem.data.time, dtype=float) if self.measured
                       else self.feat.theta / problem.omega)
        names = pvec.names
        self.i_d = names.index("subsidence") if "subsidence" in names else None
        self.i_ei = names.index("rod_bending_stiffness") if "rod_bending_stiffness" in names else (
            names.index("rod_youngs_modulus") if "rod_youngs_modulus" in names else None)
        self.i_m = next((names.index(n) for n in ("reciprocating_mass", "crosshead_mass") if n in names), None)
        self.i_e = names.index("restitution") if "restitution" in names else None
        self.i_k = names.index("contact_stiffness") if "contact_stiffness" in names else None
        self.log: list[dict] = []
        self.refined: list[np.ndarray] = []

    # ------------------------------------------------------------------ model
    def model(self, u: np.ndarray) -> dict | None:
        """Model channels on the uniform crank-angle grid at ``u`` (``None`` if it failed)."""
        key = np.asarray(u, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key]
        values = self.p.pvec.values(u)
        try:
            pset = self.p.pvec.parameter_set(values)
            out = self._checked(self.sim.simulate(pset, self.grid_t, self.p.channels).channels)
        except (SolverError, ParameterError) as e:
            out = self._failed(values, e.message)
        return self._keep(key, out)

    def models(self, us: list[np.ndarray]) -> list[dict | None]:
        """:meth:`model` at every ``u`` of ``us``, in order; the ones not cached simulated side by
        side on the problem's workers when it has them (:attr:`Problem.parallel
        <xh_dae.estimation.problem.Problem.parallel>`). The serial loop is then replayed with
        those simulations standing in for its own, so the channels, the counts and the cache are
        the serial loop's."""
        keys = [np.asarray(u, dtype=float).tobytes() for u in us]
        first = {key: k for k, key in reversed(list(enumerate(keys))) if key not in self._cache}
        if not (self.p.parallel and len(first) > 1):
            return [self.model(u) for u in us]
        todo = sorted(first.items(), key=lambda t: t[1])  # (key, index) of the distinct points not cached
        outcomes = self.p.simulate_elsewhere(self.sim, [us[k] for _, k in todo], self.grid_t, self.p.channels)
        if outcomes is None:  # no workers after all: here
            return [self.model(u) for u in us]
        fresh: dict[bytes, tuple] = {}  # key -> ("ok", channels) / ("failed", message); others: here
        for (key, _), got in zip(todo, outcomes):
            if got is None:
                continue
            channels, message = got
            if message is None:
                try:
                    fresh[key] = ("ok", self._checked(channels))
                except SolverError as e:
                    fresh[key] = ("failed", e.message)
            else:
                fresh[key] = ("failed", message)
        out = []
        for u, key in zip(us, keys):
            if key in self._cache or key not in fresh:  # a hit, or to be simulated: as the serial loop
                out.append(self.model(u))
                continue
            kind, got = fresh.pop(key)
            if kind == "failed":
                got = self._failed(self.p.pvec.values(u), got)
            out.append(self._keep(key, got))
        return out

    def _checked(self, channels: dict) -> dict:
        """Simulated channels as the features need them (binned for a measured drive); raises on NaN."""
        if not all(np.all(np.isfinite(v)) for v in channels.values()):
            raise SolverError("NaN in the simulation")
        return {c: self.feat.binned(v) for c, v in channels.items()} if self.measured else channels

    def _failed(self, values: dict, message: str) -> None:
        self.failures += 1
        log.info("initialisation: simulation failed at %s: %s",
                 ", ".join(f"{k} = {v:.6g}" for k, v in values.items()), message)

    def _keep(self, key: bytes, out: dict | None) -> dict | None:
        """Count one simulation and cache its channels (the last 64)."""
        self.simulations += 1
        if len(self._cache) > 64:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = out
        return out

    def feature_residual(self, u: np.ndarray, w_deg: float) -> tuple[np.ndarray, float]:
        """Smoothed-feature residual at ``u`` and width ``w_deg``, and the phase used."""
        return self._residual_of(self.model(u), w_deg)

    def _residual_of(self, m: dict | None, w_deg: float) -> tuple[np.ndarray, float]:
        if m is None:
            return np.full(2 * len(self.p.channels) * self.feat.M, _FAILED), 0.0
        return self.feat.residual(m, w_deg)

    def feature_cost(self, u: np.ndarray, w_deg: float) -> float:
        return self._cost_of(self.model(u), w_deg)

    def _cost_of(self, m: dict | None, w_deg: float) -> float:
        r, _ = self._residual_of(m, w_deg)
        return float(r @ r)

    # ------------------------------------------------------------------ rod load
    def _ei_item(self):
        return self.p.pvec.items[self.i_ei] if self.i_ei is not None else None

    def _stiffness(self, values: dict) -> float:
        """E·I [N m²] at fitted ``values`` (fitted, or the parameter set's)."""
        if self.i_ei is None:
            return bending_stiffness(self.p.pvec.params)
        it = self._ei_item()
        v = values[it.name]
        return v if it.name == "rod_bending_stiffness" else v * second_moment(self.p.pvec.params)

    def _set_stiffness(self, u: np.ndarray, ei: float) -> None:
        it = self._ei_item()
        v = ei if it.name == "rod_bending_stiffness" else ei / second_moment(self.p.pvec.params)
        u[self.i_ei] = float(np.clip(it.to_u(float(np.clip(v, it.lower, it.upper))), 0.0, 1.0))

    def rod_load_range(self) -> tuple[float, float]:
        """Range of the rod preload P = d·E·I [N m³] the bounds allow."""
        dit = self.p.pvec.items[self.i_d]
        if self.i_ei is None:
            ei = self._stiffness({})
            return dit.lower * ei, dit.upper * ei
        it = self._ei_item()
        lo_ei, hi_ei = (self._stiffness({it.name: it.lower}), self._stiffness({it.name: it.upper}))
        return min(dit.lower * lo_ei, dit.lower * hi_ei), dit.upper * hi_ei

    def with_rod_load(self, u: np.ndarray, load: float) -> np.ndarray:
        """``u`` moved to rod preload ``load`` = d·E·I: d changes at E·I of ``u`` while d is in
        its bounds, then E·I changes with d at its bound."""
        u = u.copy()
        pvec = self.p.pvec
        dit = pvec.items[self.i_d]
        ei = self._stiffness(pvec.values(u))
        d = load / ei if ei > 0 else dit.upper
        if self.i_ei is not None and not dit.lower <= d <= dit.upper:
            d = float(np.clip(d, dit.lower, dit.upper))
            if d > 0:
                self._set_stiffness(u, load / d)
        u[self.i_d] = dit.to_u(float(np.clip(d, dit.lower, dit.upper)))
        return u

    # ------------------------------------------------------------------ stages
    def scan(self, base: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """Widest-feature cost on a grid of rod preload × mass (module doc); best candidates."""
        w0 = self.opt.widths_deg[0]
        n_load, n_mass = (list(self.opt.scan) + [self.opt.scan[-1]])[:2]
        pts = [base.copy()]
        shape = None
        if self.i_d is not None or self.i_m is not None:
            loads = [None]
            if self.i_d is not None:
                lo, hi = self.rod_load_range()
                loads = list(lo + (hi - lo) * (np.arange(n_load) + 0.5) / n_load)
            masses = [None] if self.i_m is None else list((np.arange(n_mass) + 0.5) / n_mass)
            rests = [None]
            if self.i_e is not None:  # the bounce pattern changes the envelope most: scan it too
                it = self.p.pvec.items[self.i_e]
                rests = [it.to_u(float(np.clip(e, it.lower, it.upper))) for e in self.opt.restitutions]
            stiffs = [None]
            if self.i_k is not None:  # and the contact's stiffness, relative to its initial value
                it = self.p.pvec.items[self.i_k]
                stiffs = [it.to_u(float(np.clip(f * it.initial, it.lower, it.upper)))
                          for f in self.opt.stiffness_factors]
            shape = (len(rests) * len(stiffs), len(loads), len(masses))
            for ue, uk in ((a, b) for a in rests for b in stiffs):
                for load in loads:
                    for um in masses:
                        u = base.copy()
                        if ue is not None:
                            u[self.i_e] = ue
                        if uk is not None:
                            u[self.i_k] = uk
                        if um is not None:
                            u[self.i_m] = um
                        if load is not None:
                            u = self.with_rod_load(u, load)
                        pts.append(u)
        costs = np.array([self._cost_of(m, w0) for m in self.models(pts)])
        self._scan_points += len(pts)
        order = list(np.argsort(costs))
        chosen: list[int] = []
        if shape is not None:
            grid_costs = costs[1:].reshape(shape)

            def is_local_min(flat):
                idx = np.unravel_index(flat, shape)
                for j in range(len(shape)):
                    for s in (-1, 1):
                        nb = list(idx)
                        nb[j] += s
                        if 0 <= nb[j] < shape[j] and grid_costs[tuple(nb)] < grid_costs[idx]:
                            return False
                return True

            for k in order:
                if len(chosen) >= self.opt.starts:
                    break
                if k == 0 or is_local_min(k - 1):
                    chosen.append(k)
        for k in order:
            if len(chosen) >= self.opt.starts:
                break
            if k not in chosen:
                chosen.append(k)
        self.log.append({"stage": "scan", "width_deg": w0, "points": len(pts),
                         "best": [{"cost": float(costs[k]), "at": self._named(pts[k])} for k in chosen]})
        return [(float(costs[k]), pts[k]) for k in chosen]

    def _named(self, u) -> dict:
        return {k: v for k, v in self.p.pvec.values(u).items() if k != PHASE}

    def _lm_residual(self, u: np.ndarray, idx: list[int], w_deg: float):
        """``x -> (feature residual, ok)`` at ``u`` with the coordinates ``idx`` set to ``x``."""
        def fun(x):
            v = self._with(u, idx, x)
            r, _ = self.feature_residual(v, w_deg)
            return r, self.model(v) is not None  # cached: no new simulation
        return fun

    def refine(self, u_start: np.ndarray, w_deg: float) -> tuple[np.ndarray, float]:
        """Bounded least squares on the features at width ``w_deg`` from ``u_start`` (½ Σ r², :func:`broyden_lm`)."""
        lo, hi = self.p.pvec.u_bounds
        lo, hi = lo[self.phys], hi[self.phys]
        c0 = 0.5 * self.feature_cost(u_start, w_deg)
        res = broyden_lm(self._lm_residual(u_start, self.phys, w_deg), u_start[self.phys], lo, hi,
                         max_nfev=self.opt.max_evaluations, **LM_SETTINGS)
        u = self._with(u_start, self.phys, res.x)
        self.log.append({"stage": "refine", "width_deg": w_deg, "initial_cost": c0, "cost": res.cost,
                         "evaluations": res.evaluations, "at": self._named(u)})
        return u, res.cost

    def valley(self, u: np.ndarray, w_deg: float) -> list[tuple[float, np.ndarray]]:
        """Scan d along the rod-preload valley d·E·I = const through ``u`` (module doc)."""
        if self.i_d is None or self.i_ei is None or self.opt.valley < 2:
            return [(self.feature_cost(u, w_deg), u)]
        load = self.p.pvec.items[self.i_d].from_u(u[self.i_d]) * self._stiffness(self.p.pvec.values(u))
        dit = self.p.pvec.items[self.i_d]
        it = self._ei_item()
        lo_ei, hi_ei = self._stiffness({it.name: it.lower}), self._stiffness({it.name: it.upper})
        # the part of the valley inside the box: d in its bounds and E I = P / d in its bounds
        d_lo, d_hi = max(dit.lower, load / hi_ei), min(dit.upper, load / lo_ei)
        pts = [u]
        if d_hi > d_lo:
            for d in d_lo + (d_hi - d_lo) * (np.arange(self.opt.valley) + 0.5) / self.opt.valley:
                if d <= 0:
                    continue
                v = u.copy()
                v[self.i_d] = dit.to_u(float(d))
                self._set_stiffness(v, load / d)
                pts.append(v)
        if self.opt.profile:
            others = [i for i in self.phys if i != self.i_d]
            lo, hi = self.p.pvec.u_bounds
            profiled = []
            for v in pts:
                res = broyden_lm(self._lm_residual(v, others, w_deg), v[others], lo[others], hi[others],
                                 max_nfev=self.opt.profile_evaluations, **LM_SETTINGS)
                profiled.append(self._with(v, others, res.x))
            pts = profiled
        costs = [self._cost_of(m, w_deg) for m in self.models(pts)]
        self._scan_points += len(pts)
        order = np.argsort(costs)
        picked = [(float(costs[k]), pts[k]) for k in order[:self.opt.valley_starts]]
        self.log.append({"stage": "valley", "width_deg": w_deg, "points": len(pts), "rod_load": load,
                         "best": [{"cost": c, "at": self._named(v)} for c, v in picked]})
        return picked

    @staticmethod
    def _with(u: np.ndarray, idx: list[int], x: np.ndarray) -> np.ndarray:
        v = u.copy()
        v[idx] = x
        return v

    def finish(self, u: np.ndarray) -> np.ndarray:
        """Continue ``u`` through the remaining widths; set the phase and the biases."""
        phase = None
        for w in self.opt.widths_deg[1:]:
            u, _ = self.refine(u, w)
        pvec = self.p.pvec
        if pvec.has_phase:
            _, phase = self.feature_residual(u, self.opt.widths_deg[-1])
            u = u.copy()
            u[pvec.index(PHASE)] = pvec.items[pvec.index(PHASE)].to_u(phase)
        for i, it in enumerate(pvec.items):  # biases: the data means (module doc)
            if it.name.startswith("bias:"):
                u[i] = it.to_u(self.feat.mean[it.name[5:]])
        return u

    def starts(self, seeds: list[np.ndarray] | None = None):
        """Starting points for the raw fit, best first (a generator: later ones cost more).

        Scan → refine at the widest width → scan along the d·E·I = const valley at that width
        (profiled in the thorough pass) → refine again → continuation through the narrower
        widths. ``seeds`` (the refined points of an earlier pass) join this pass's refined scan
        points, all taken in the order of their cost.
        """
        w0 = self.opt.widths_deg[0]
        base = self.p.pvec.u0()
        refined = [self.refine(u, w0) for _, u in self.scan(base)]
        if seeds is not None:  # and the earlier pass's refinements, costed on this pass's features
            refined += [(u, 0.5 * self.feature_cost(u, w0)) for u in seeds]
        self.refined = [u for u, _ in sorted(refined, key=lambda t: t[1])]
        for u in self.refined:
            for _, v in self.valley(u, w0):
                if v is not u:
                    v, _ = self.refine(v, w0)
                yield self.finish(v)

    def report(self) -> dict:
        return {"strategy": "seeded scan of rod preload d*E*I x mass on smoothed-envelope features, "
                            "refinement, scan along the d*E*I = const valley, continuation over "
                            "smoothing widths, then the raw fit",
                "scan_points": self._scan_points, "simulations": self.simulations,
                "failed_simulations": self.failures, "widths_deg": list(self.opt.widths_deg),
                "stages": self.log}
