r"""Revolution-to-revolution spread of the estimates: cheap re-fits on blocks of a long record.

A fit uses a window of the record (:meth:`~xh_dae.estimation.dataset.Dataset.window`); the rest
of a long record still says how much the estimates move from revolution to revolution. The
record's complete revolutions are cut into blocks of ``block_revolutions`` (default 1); up to
``blocks`` of them, spread evenly over the record (first and last included), are re-fitted,
warm-started at the main estimate:

1. The blocks' samples are stacked (at most ``blocks`` × ``block_revolutions`` revolutions are
   held, whatever the record's length) and the model is simulated once at the main estimate on
   all of them — folded onto one revolution like every fit — with the crank angle of every sample
   :math:`\theta_i = \omega (t_i - t_w) + \varphi` carried from the window (:math:`t_w` its first
   sample) or taken from the crank-angle column. The Jacobian (forward differences, the phase
   column exact) costs one more simulation per physical parameter: 1 + p simulations for all
   blocks together.
2. Each block's re-fit is one Gauss–Newton step from the main estimate on the block's rows of
   that residual and Jacobian, :math:`\Delta u_b = -(J_b^\mathsf{T} J_b)^{-1} J_b^\mathsf{T}
   r_b`, with a phase, biases and gains of its own (the gains with the main fit's prior rows;
   robust losses through their IRLS weights). The
   blocks differ from the window by noise, i.e. by about a standard error, far inside the range
   where the residual is linear in ``u`` (the forward-difference step, 1e-4 of the bounded
   range, is larger); a block whose step is larger than :data:`LINEAR_STEP` in ``u`` (a
   revolution that really differs) or leaves the bounds is re-fitted in full: scipy's ``trf``
   least squares on that block alone from the step's point, at most ``max_evaluations``
   evaluations, weighted with the main fit's noise levels (``"method": "least squares"``).
3. A block's standard errors come from its Jacobian rows and its residual variance.

The summary (:meth:`Spread.to_dict`, ``fit.json["d_spread"]``) lists the blocks' estimates and
gives, per physical parameter, the mean, the standard deviation across blocks and its ratio to
the blocks' median standard error: a ratio near 1 means the blocks scatter as the noise lets
them; well above 1, the machine (or a model error) changes from revolution to revolution.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..errors import ParameterError, SolverError, UsageError
from ..physics.kinematics import crank_speed
from .dataset import Dataset
from .optimiser import OptimiserOptions
from .parameters import BIAS_PREFIX, GAIN_PREFIX, MODEL_NUISANCE, PHASE, ParameterVector, parse_fit_names
from .problem import Problem
from .result import LOSS_WEIGHTS
from .simulate import Simulator

log = logging.getLogger(__name__)

#: blocks re-fitted by default (``xh-fit --spread``)
DEFAULT_BLOCKS = 8
#: largest Gauss-Newton step in ``u`` of a physical parameter taken as it is (module doc); larger: a
#: full re-fit of the block. 10 x the forward-difference step, 1e-3 of the bounded range (1 um of d)
LINEAR_STEP = 1e-3


@dataclass
class SpreadOptions:
    """Settings of :func:`block_spread` (module doc)."""

    blocks: int = DEFAULT_BLOCKS
    block_revolutions: int = 1
    max_evaluations: int = 12
    xtol: float = 1e-6
    ftol: float = 1e-6

    def validate(self) -> None:
        if self.blocks < 0:
            raise UsageError(f"--spread {self.blocks} must be >= 0", "0 switches the spread off; e.g. 8")
        if self.block_revolutions < 1:
            raise UsageError(f"--block-revolutions {self.block_revolutions} must be >= 1", "e.g. 1")
        if self.max_evaluations < 2:
            raise UsageError("max_evaluations of a block must be >= 2", "e.g. 12")


@dataclass
class Spread:
    """Per-block estimates and their scatter (module doc)."""

    blocks: list = field(default_factory=list)
    names: list = field(default_factory=list)
    options: dict = field(default_factory=dict)
    record_revolutions: int = 0
    wall_s: float = 0.0
    simulations: int = 0

    def values(self, name: str) -> np.ndarray:
        """Estimates of ``name`` of the blocks that were fitted."""
        return np.array([b["estimates"][name]["value"] for b in self.blocks if b["ok"]])

    def stats(self, name: str) -> dict:
        v = self.values(name)
        se = np.array([b["estimates"][name]["stderr"] for b in self.blocks if b["ok"]])
        std = float(np.std(v, ddof=1)) if v.size > 1 else float("nan")
        med_se = float(np.median(se)) if se.size else float("nan")
        return {"mean": float(np.mean(v)) if v.size else float("nan"), "std": std,
                "min": float(v.min()) if v.size else float("nan"), "max": float(v.max()) if v.size else float("nan"),
                "median_block_stderr": med_se,
                "std_over_stderr": std / med_se if med_se > 0 and math.isfinite(std) else float("nan")}

    def to_dict(self) -> dict:
        """``fit.json["d_spread"]``: the subsidence's statistics at the top, every parameter's below."""
        out = {"method": "re-fit of blocks of the record warm-started at the estimate (estimation/spread.py)",
               "blocks_fitted": sum(b["ok"] for b in self.blocks), "blocks": self.blocks,
               "record_complete_revolutions": self.record_revolutions, "options": dict(self.options),
               "wall_s": self.wall_s, "simulations": self.simulations,
               "parameters": {n: self.stats(n) for n in self.names}}
        if "subsidence" in self.names:
            out.update({k: v for k, v in self.stats("subsidence").items()})
            out["unit"] = "m"
        return out


def block_starts(total: int, block_revolutions: int, blocks: int) -> list[int]:
    """First revolutions of up to ``blocks`` non-overlapping blocks spread evenly over ``total``."""
    available = total // block_revolutions
    if available < 1 or blocks < 1:
        return []
    picks = np.unique(np.round(np.linspace(0, available - 1, min(blocks, available))).astype(int))
    return [int(k) * block_revolutions for k in picks]


def _stack(blocks: list[Dataset]) -> Dataset:
    """The blocks' samples one after the other (times as in the record: increasing, with gaps)."""
    first = blocks[0]
    return first._copy(time=np.concatenate([b.time for b in blocks]),
                       channels={c: np.concatenate([b.channels[c] for b in blocks]) for c in first.channels},
                       crank_angle=None if first.crank_angle is None else
                       np.concatenate([b.crank_angle for b in blocks]), window_info=None)


def _estimates(pvec, u, J, r) -> tuple[dict, float]:
    """Physical estimates with standard errors from Jacobian rows ``J`` and residual ``r``."""
    n, p = J.shape
    s2 = float(r @ r) / max(n - p, 1)
    cov = s2 * np.linalg.pinv(J.T @ J)
    se_u = np.sqrt(np.maximum(np.diag(cov), 0.0))
    dxdu = pvec.dx_du(u)
    vals = pvec.values(u)
    est = {it.name: {"value": float(vals[it.name]), "stderr": float(abs(dxdu[i]) * se_u[i]), "unit": it.unit}
           for i, it in enumerate(pvec.items) if it.kind != "nuisance"}
    return est, s2


def block_spread(record: Dataset, params, result, names, *, bounds=None, options=None,
                 spread: SpreadOptions | None = None, rod_modes: int = 4, compiled="auto",
                 linear_solver: str | None = "qr", simulator: Simulator | None = None) -> Spread:
    """Re-fit blocks of ``record`` starting at ``result``'s estimates (module doc).

    Parameters
    ----------
    record
        The whole record (a :class:`Dataset` as loaded, not the fit's window).
    params
        The parameter set of the fit (structure, fixed values).
    result
        The main :class:`~xh_dae.estimation.result.FitResult` (estimates, noise levels, the
        simulation settings it ended with, the window's first sample).
    names, bounds
        The fitted parameters and their bounds, as given to the fit.
    options
        The fit's :class:`~xh_dae.estimation.optimiser.OptimiserOptions` (loss, f_scale, fd_step,
        Jacobian).
    spread
        :class:`SpreadOptions`.
    rod_modes, compiled, linear_solver, simulator
        The model (a :class:`Simulator` to reuse, or the settings of a new one; tolerance and
        warm-up are the ones the fit ended with).

    Returns
    -------
    Spread

    Raises
    ------
    UsageError
        For a keyphasor record: the blocks are folded at one constant speed, so the measured
        speed changes would enter the spread (std 51 × the standard error on
        ``data/samples/monitor_keyphasor.csv``, a ±2 % swing).
    """
    if record.keyphasor is not None:
        raise UsageError("the block spread of a keyphasor record: the block re-fits fold the record at constant "
                         "speed, which the measured speed changes would bias",
                         "fit other windows instead (xh-fit --start-revolution K)")
    so = spread or SpreadOptions()
    so.validate()
    opts = options or OptimiserOptions()
    names = parse_fit_names(names)
    wall = time.perf_counter()
    period = 2 * math.pi / crank_speed(params)
    omega = 2 * math.pi / period
    total = record.complete_revolutions(period)
    starts = block_starts(total, so.block_revolutions, so.blocks)
    out = Spread(names=list(names), options=dict(so.__dict__), record_revolutions=total)
    if not starts:
        return out
    values = {k: e.value for k, e in result.estimates.items()}
    # contact nuisance parameters are held at the main fit's values; the sensor gains are
    # fitted per block like the biases
    contact = {k: values[k] for k in MODEL_NUISANCE if k in values and k not in names}
    if contact:
        params = params.updated(contact)
    biases = [k[len(BIAS_PREFIX):] for k in values if k.startswith(BIAS_PREFIX)]
    gains = [k[len(GAIN_PREFIX):] for k in values if k.startswith(GAIN_PREFIX)]
    # the blocks' gains carry the main fit's prior
    gain_sigma = next((d["prior"]["sigma"] for d in result.settings.get("parameters", [])
                       if d["name"].startswith(GAIN_PREFIX) and "prior" in d), None)
    sim_settings = result.settings.get("simulation", {})
    sim = simulator or Simulator(params, rod_modes=rod_modes, rtol=sim_settings.get("rtol", 1e-8),
                                 warmup=sim_settings.get("warmup_revolutions", 1),
                                 linear_solver=linear_solver, compiled=compiled)
    sigma = result.settings.get("channel_sigma_prior_m_s2") or None
    t_window = float(result.dataset.get("t_start_s", record.time[0]))
    blocks = [record.window(period, so.block_revolutions, k) for k in starts]
    stacked = _stack(blocks)
    has_phase = PHASE in values

    def vector(data: Dataset, physical: dict, extra: dict, t_ref: float) -> tuple[ParameterVector, np.ndarray]:
        """Parameters on ``data`` at ``physical`` and ``extra`` (biases, the phase at time ``t_ref``)."""
        phase0 = 0.0
        if has_phase:  # the crank angle at the data's first sample
            phase0 = math.remainder(extra[PHASE] + omega * (float(data.time[0]) - t_ref), 2 * math.pi)
        scales = {c: float(np.sqrt(np.mean(v ** 2))) for c, v in data.channels.items()}
        pv = ParameterVector(params, names, bounds=bounds, initial=physical, phase=has_phase, biases=biases,
                             phase_initial=phase0, bias_scales=scales, gains=gains, gain_sigma=gain_sigma)
        u = pv.to_u({**pv.values(pv.u0()), **{BIAS_PREFIX + b: extra[BIAS_PREFIX + b] for b in biases},
                     **{GAIN_PREFIX + g: extra[GAIN_PREFIX + g] for g in gains}})
        return pv, u

    # 1. one simulation (and its Jacobian) at the main estimate on all blocks
    pvec, u0 = vector(stacked, {n: values[n] for n in names}, values, t_window)
    problem = Problem(stacked, pvec, sim, sigma=sigma, jacobian=opts.jacobian, fd_step=opts.fd_step)
    try:
        ev = problem.evaluate(u0)
        J = problem.jacobian(u0) if ev.ok else None
    finally:
        problem.close()
    out.simulations += problem.counters.simulations
    if J is None:  # the estimate cannot be simulated on the blocks: every block on its own
        log.warning("spread: the simulation at the estimate failed on the stacked blocks (%s); re-fitting "
                    "each block by least squares", ev.error)
        values_stacked = pvec.values(u0)
        for k, block in zip(starts, blocks):
            t0 = time.perf_counter()
            entry = {"start_revolution": k, "revolutions": so.block_revolutions,
                     "t_start_s": float(block.time[0]), "samples": block.n}
            entry.update(_refit(block, vector, values_stacked, float(stacked.time[0]), sim, sigma, opts, so))
            out.simulations += entry.pop("_simulations", 0)
            entry["wall_s"] = time.perf_counter() - t0
            out.blocks.append(entry)
        out.wall_s = time.perf_counter() - wall
        return out
    r = ev.r
    lo, hi = pvec.u_bounds
    N = stacked.n
    n_ch = len(problem.channels)
    offset = 0
    phys = [i for i, it in enumerate(pvec.items) if it.kind != "nuisance"]
    for k, block in zip(starts, blocks):
        t0 = time.perf_counter()
        rows = np.concatenate([np.arange(offset, offset + block.n) + c * N for c in range(n_ch)]
                              + [np.arange(N * n_ch, r.size)])  # and the priors' rows
        offset += block.n
        Jb, rb = J[rows], r[rows]
        if opts.loss != "linear":  # robust loss: IRLS weights at the estimate
            wts = np.sqrt(LOSS_WEIGHTS[opts.loss]((rb / opts.f_scale) ** 2))
            Jb, rb = Jb * wts[:, None], rb * wts
        step = np.linalg.lstsq(Jb, -rb, rcond=None)[0]
        u = u0 + step
        entry = {"start_revolution": k, "revolutions": so.block_revolutions, "t_start_s": float(block.time[0]),
                 "samples": block.n, "ok": True, "method": "Gauss-Newton step"}
        large = float(np.max(np.abs(step[phys]))) if phys else 0.0
        if large > LINEAR_STEP or np.any(u < lo) or np.any(u > hi):
            entry.update(_refit(block, vector, pvec.values(np.clip(u, lo, hi)), float(stacked.time[0]), sim, sigma,
                                opts, so))
            out.simulations += entry.pop("_simulations", 0)
        else:
            est, s2 = _estimates(pvec, u, Jb, rb + Jb @ step)
            entry.update({"estimates": est, "chi2_reduced": s2, "step_u": large})
            if has_phase:  # the block's own phase is at its first sample
                entry["phase_deg"] = math.degrees(math.remainder(
                    pvec.values(u)[PHASE] + omega * (float(block.time[0]) - float(stacked.time[0])), 2 * math.pi))
        entry["wall_s"] = time.perf_counter() - t0
        out.blocks.append(entry)
        if entry["ok"]:
            log.info("spread: revolution %d: %s (%s)", k,
                     ", ".join(f"{n_} = {v['value']:.6g}" for n_, v in entry["estimates"].items()),
                     entry["method"])
    out.wall_s = time.perf_counter() - wall
    return out


def _refit(block: Dataset, vector, start: dict, t_ref: float, sim, sigma, opts, so) -> dict:
    """Full least-squares re-fit of one block from ``start`` (phase at ``t_ref``; module doc, step 2)."""
    physical = {k: v for k, v in start.items()
                if k != PHASE and not k.startswith(BIAS_PREFIX) and not k.startswith(GAIN_PREFIX)}
    pvec, u0 = vector(block, physical, {**start, PHASE: start.get(PHASE, 0.0)}, t_ref)
    problem = Problem(block, pvec, sim, sigma=sigma, jacobian=opts.jacobian, fd_step=opts.fd_step)
    entry = {"method": "least squares", "ok": False}
    try:
        res = least_squares(problem.residual, u0, jac=problem.jacobian, bounds=pvec.u_bounds, method="trf",
                            x_scale="jac", loss=opts.loss, f_scale=opts.f_scale, max_nfev=so.max_evaluations,
                            xtol=so.xtol, ftol=so.ftol)
        ev = problem.evaluate(res.x)
        if not ev.ok:
            raise SolverError(ev.error or "the simulation failed at the block's optimum")
        est, s2 = _estimates(pvec, res.x, np.asarray(res.jac), ev.r)
        entry.update({"ok": True, "estimates": est, "chi2_reduced": s2, "status": int(res.status),
                      "converged": bool(res.status > 0), "evaluations": int(res.nfev)})
        if PHASE in pvec.names:
            entry["phase_deg"] = math.degrees(pvec.values(res.x)[PHASE])
    except (SolverError, ParameterError) as e:
        entry["error"] = str(e)
        log.warning("spread: the block at t = %.6g s could not be fitted: %s", float(block.time[0]), e)
    finally:
        problem.close()
    entry["_simulations"] = problem.counters.simulations
    return entry
