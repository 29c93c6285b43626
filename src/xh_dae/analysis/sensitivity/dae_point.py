r"""The DAE's sweep point (``xh-report sensitivity --model dae``): jump angles and dθ_j/dk by IDAS sensitivities.

:func:`dae_point` is the DAE's point function in the protocol of
:mod:`xh_dae.analysis.sensitivity.registry` (registered there as ``"dae"``). At one sweep value of a
parameter k it simulates the compressor DAE with its forward sensitivities w.r.t. k
(:mod:`~xh_dae.analysis.sensitivity.dae_run`), finds the jump angles of the last revolution and
differentiates them by the implicit-function theorem (:mod:`~xh_dae.analysis.sensitivity.dae_events`),
and checks the derivatives against central finite differences from two more simulations at k ± h.

Finite differences
------------------
Central differences (θ(k + h) − θ(k − h))/2h of plain simulations (no sensitivities) from the *same
initial guess* as the nominal run (projected onto the constraints at k ± h), so that FD and AD
differentiate the same map k ↦ θ_j (the start-up transient has decayed anyway). One step per point
(two simulations), from the fold normal form of the event signal at each root,
δ_j ≈ H_t² / (2 H_tt H_k) (the distance along k to where two jumps meet; the DAE version of
:func:`~xh_dae.analysis.branches.fold_offset`)::

    h = clip(η · min(min_j |δ_j|, S),  η_min · S,  η · S),     S the sweep scale,

    bilateral: η = 1e-2, η_min = 2e-5;      contact: η = η_min = 1e-5.

The truncation error of the central difference is ~ (h/δ)²/8 near a square-root fold, its noise
~ ε/(h |θ'|) with ε the integration noise of an angle. That noise is why the DAE sweep integrates at
**rtol 1e-10, atol 1e-12** (not ``xh-sim``'s 1e-8/1e-10): at 1e-8 the bilateral relative differences
were ~4e-5 at h = 2e-3 S and ~1e-3 at 2e-4 S, so h could not follow a fold; at 1e-10 ε is
7e-11..3e-10 rad typically, at most 5e-9 (:data:`ANGLE_NOISE_RAD`), and h = 1.8e-8 m, 1.8 µm from the
C/D merge, still gives 2e-5. The contact guide's lift-off angles vary on much smaller parameter scales
than their fold estimate says (the impact-speed memory switches within 1e-8 m of penetration, and
events couple through the revolution: a lift-off's curvature follows another one's fold): measured at
rtol 1e-10, relative differences ≤ 1e-4 at h = 2e-5 S for subsidence, but 1e-3..1e-2 at 2e-4 S, and
for a speed sweep ~1e-4 only at ≤ 1e-5 S — hence the small fixed step.

The relative difference is |AD − FD| / max(|AD|, |FD|, r/target) with r = ε/(2h) the resolution of
the FD (``fd_resolution``): smaller derivatives cannot be checked to the target by this FD (a jump in
the suction phase does not depend on the discharge pressure: its AD is 1e-23, its FD noise).

Near switch
-----------
A jump is flagged ``near switch`` — shown, but left out of the ≤ 1e-3 target — when

* the FD runs at k ± h see a different event sequence than the nominal run (a birth/death of jumps
  or, for contact, a bounce appearing or vanishing inside the stencil: the difference quotient then
  spans a discontinuity and is not a derivative), or the jump has no partner there;
* the estimated FD truncation error (h/δ_j)²/8 exceeds :data:`TRUNCATION_FLAG` = 1e-4 (next to a
  fold, where h cannot shrink further without the noise dominating, the FD is not accurate enough
  to check the AD to a tenth of the target);
* (added by :func:`~xh_dae.analysis.sensitivity.assemble.flag_neighbour_switches`) a neighbouring
  sweep point has a different event sequence
  (:func:`~xh_dae.analysis.sensitivity.dae_events.event_signature`): a birth/death, or a change of
  the impact sequence, lies within one sweep step, where dθ/dk varies without bound (fold) or θ_j
  itself may jump (which contact end is the lift-off changes).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from ...errors import SolverError, UsageError
from ...models.compressor_dae import structure_of
from ...physics.kinematics import crank_speed
from ...physics.rodload import ROD_LOAD_FIELDS, rod_load_reversal_sampled
from ...solvers import compile as _compile
from .dae_events import event_derivatives, find_events, match_jumps, wrap
from .dae_run import contact_law_is_sensitivity_safe, output_window, parameter_partials, signal_sensitivities, \
    signals, simulate
from .ranges import PYTHON_NAMES, ArgumentNames

TWO_PI = 2.0 * math.pi

GUIDES = ("contact", "bilateral")
#: defaults of the DAE sweep (``xh-report sensitivity --model dae``)
DEFAULT_GUIDE = "contact"
DEFAULT_ROD_MODES = 4
DEFAULT_CYCLES = 3
DEFAULT_POINTS_PER_REV = 360
DEFAULT_RTOL, DEFAULT_ATOL = 1e-10, 1e-12
#: FD step factors (η, η_min) per guide model (module doc)
FD_ETA = {"bilateral": (1e-2, 2e-5), "contact": (1e-5, 1e-5)}
#: acceptance threshold of the AD-vs-FD relative difference for the DAE (away from switches)
AD_FD_TARGET = 1e-3
#: estimated FD truncation error above which a jump is flagged "near switch"
TRUNCATION_FLAG = 1e-4
#: integration noise of a jump angle between runs at nearby k [rad], default tolerances: the largest
#: |θ(k + h) − θ(k − h) − 2h dθ/dk| measured at tiny h over 12-point sweeps of subsidence, speed and
#: discharge pressure (bilateral N = 0, 2, 4: medians 7e-11..3e-10, largest 5.1e-9; contact N = 2:
#: largest 1.5e-9). The FD resolves derivatives down to ε/(2h).
ANGLE_NOISE_RAD = 5e-9


def dae_options(**options) -> dict:
    """The DAE sweep's options: ``guide``, ``rod_modes``, ``cycles``, ``points_per_rev``, ``rtol``, ``atol``
    with the defaults of :func:`dae_point` filled in (and any further options as given)."""
    return {"guide": DEFAULT_GUIDE, "rod_modes": DEFAULT_ROD_MODES, "cycles": DEFAULT_CYCLES,
            "points_per_rev": DEFAULT_POINTS_PER_REV, "rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL, **options}


def fd_step(offsets, scale: float, guide: str = "bilateral") -> float:
    """One FD step for a point: h = clip(η min(min |δ_j|, S), η_min S, η S) (module doc)."""
    eta, eta_min = FD_ETA[guide]
    d = np.abs(np.asarray(offsets, dtype=float))
    dmin = float(np.min(d)) if d.size else math.inf
    return float(np.clip(eta * min(dmin, scale), eta_min * scale, eta * scale))


def fd_step_rule(guide: str) -> str:
    """The step rule of :func:`fd_step` for ``guide`` in one line (``summary.json``)."""
    eta, eta_min = FD_ETA[guide]
    return f"h = clip({eta:g}*min(|delta|, S), {eta_min:g}*S, {eta:g}*S), delta = H_t^2/(2 H_tt H_k) (guide {guide})"


def check_options(guide: str = DEFAULT_GUIDE, rod_modes: int = DEFAULT_ROD_MODES, cycles: int = DEFAULT_CYCLES,
                  points_per_rev: int = DEFAULT_POINTS_PER_REV, names: ArgumentNames = PYTHON_NAMES, **_) -> None:
    """Raise :class:`~xh_dae.errors.UsageError` for options :func:`dae_point` would reject (before a sweep).

    ``names`` says how the caller names the options (keywords, or ``--rod-modes`` ... on the command line).
    """
    opt = names.option
    if guide not in GUIDES:
        raise UsageError(f"{names.given(opt('guide'), guide)}: unknown guide model", f"use one of: {', '.join(GUIDES)}")
    if not 0 <= int(rod_modes) <= 12:
        raise UsageError(f"{names.given(opt('rod_modes'), rod_modes)} is out of range", "use 0 (static rod) to 12")
    if int(cycles) < 2:
        raise UsageError(f"{names.given(opt('cycles'), cycles)}: the DAE sweep needs at least 2 revolutions",
                         f"the first is the start-up transient; use {names.given(opt('cycles'), DEFAULT_CYCLES)} "
                         "(default)")
    if int(points_per_rev) < 16:
        raise UsageError(f"{names.given(opt('points_per_rev'), points_per_rev)} is too small",
                         f"use at least 16 (default {DEFAULT_POINTS_PER_REV})")


def dae_point(params, param: str = "subsidence", fd_scale: float | None = None, fd: bool = True, *,
              guide: str = DEFAULT_GUIDE, rod_modes: int = DEFAULT_ROD_MODES, cycles: int = DEFAULT_CYCLES,
              points_per_rev: int = DEFAULT_POINTS_PER_REV, rtol: float = DEFAULT_RTOL,
              atol: float = DEFAULT_ATOL, compiled="auto", **idas_options) -> dict:
    """The DAE at one sweep point, in the point-function protocol of :mod:`~xh_dae.analysis.sensitivity.registry`.

    Parameters
    ----------
    params
        The parameter set of this sweep point (``params[param]`` is the sweep value).
    param
        The swept parameter k.
    fd_scale
        Sweep scale S of the FD step; default ``|k|`` or 1.
    fd
        Compute the AD and FD derivatives and the rod load (``False``: jump angles only, one plain
        simulation — used to count jumps while locating births and deaths).
    guide, rod_modes
        The DAE (as :class:`~xh_dae.models.dynamic.DynamicModel`).
    cycles, points_per_rev
        Revolutions simulated (the last is analysed; ≥ 2) and output points on it.
    rtol, atol, compiled, **idas_options
        IDAS settings.

    Returns
    -------
    dict
        ``theta``, ``direction``, ``dtheta_dk``, ``dtheta_dk_fd``, ``fd_step``, ``near_switch``,
        ``switch_reason``, ``switch_signature``, ``fold_offset``, ``rod_load``, ``info`` (module doc).

    Raises
    ------
    SolverError
        IDAS failed, or contact-guide sensitivities are unavailable (the sweep records the point
        as failed).
    UsageError
        Bad options.
    """
    t_start = time.perf_counter()
    check_options(guide, rod_modes, cycles, points_per_rev)
    cycles, points_per_rev, rod_modes = int(cycles), int(points_per_rev), int(rod_modes)
    structure = structure_of(params, guide, rod_modes)
    k = float(params[param])
    scale = fd_scale if fd_scale is not None else (abs(k) or 1.0)
    omega = crank_speed(params)
    omega_k = parameter_partials(params, param)["omega_k"]
    margin = TWO_PI * cycles * abs(omega_k) * FD_ETA[guide][0] * scale / omega if fd else 0.0
    window = output_window(omega, cycles, points_per_rev, guide, margin)
    sim = functools.partial(simulate, window=window, guide=guide, rod_modes=rod_modes, rtol=rtol, atol=atol,
                            compiled=compiled, **idas_options)
    if not fd:
        run, _ = sim(params)
        ev = find_events(run, signals(run, structure, guide, params), guide, params)
        return {"theta": ev.theta, "direction": ev.direction, "switch_signature": ev.signature}

    if guide == "contact" and not contact_law_is_sensitivity_safe(float(params["contact_exponent"])):
        raise SolverError("contact-guide sensitivities are unavailable: the contact law's second derivative is NaN "
                          "out of contact (0 · ∞ from fmax(δ, 0)^n, n < 2), so IDAS cannot start the sensitivity DAE",
                          "use --guide bilateral, or make xh_dae.physics.contact.contact_force NaN-safe at δ = 0")
    stats0 = dict(_compile.STATS)
    run, guess = sim(params, sensitivity_wrt=param)
    sig = signals(run, structure, guide, params)
    ev = find_events(run, sig, guide, params)
    ad, offset = event_derivatives(run, ev, sig, signal_sensitivities(run, structure, guide, params, param), omega_k)

    h = fd_step(offset, scale, guide)
    other = {}
    for sign in (1.0, -1.0):
        p2 = params.updated({param: k + sign * h})
        r, _ = sim(p2, guess=guess)
        other[sign] = find_events(r, signals(r, structure, guide, p2), guide, p2)
    step = np.where(np.isfinite(ad), ad, 0.0) * h
    tol = 4.0 * np.abs(step) + 1e-3
    tp = match_jumps(ev, ev.theta + step, other[1.0], tol)
    tm = match_jumps(ev, ev.theta - step, other[-1.0], tol)
    fdv = wrap(tp - tm) / (2.0 * h)

    stencil_changed = other[1.0].signature != ev.signature or other[-1.0].signature != ev.signature
    reasons = []
    for j in range(ev.theta.size):
        why = []
        if stencil_changed:
            why.append(f"the event sequence changes within k ± h ({other[-1.0].signature} | {ev.signature} | "
                       f"{other[1.0].signature})")
        elif not np.isfinite(fdv[j]):
            why.append("no partner of this jump at k ± h")
        trunc = (h / abs(offset[j])) ** 2 / 8.0 if np.isfinite(offset[j]) and offset[j] != 0 else 0.0
        if trunc > TRUNCATION_FLAG:
            why.append(f"a fold {abs(offset[j]):.3g} away along k: estimated FD truncation error {trunc:.1e}")
        reasons.append("; ".join(why))

    c = window.core
    rl = rod_load_reversal_sampled(run.angle(run.t[c]), run.sol["F_x"][c]).to_dict()
    stats = run.sol.stats
    info = {"guide": guide, "rod_modes": rod_modes, "cycles": cycles, "points_per_rev": points_per_rev,
            "compiled": bool(stats.get("compiled")), "idas_steps": int(stats.get("nsteps", 0)),
            "libraries_compiled": _compile.STATS["compiled"] - stats0["compiled"],
            "libraries_reused": _compile.STATS["reused"] - stats0["reused"],
            "process_libraries_compiled": _compile.STATS["compiled"],
            "fd_step": h, "seconds": time.perf_counter() - t_start,
            "impact_theta": ev.impact.tolist(), "impacts_per_revolution": ev.n_impacts}
    n = ev.theta.size
    return {"theta": ev.theta, "direction": ev.direction, "dtheta_dk": ad, "dtheta_dk_fd": fdv,
            "fd_step": np.full(n, h), "fd_resolution": np.full(n, ANGLE_NOISE_RAD / (2 * h)),
            "near_switch": np.array([bool(r) for r in reasons], dtype=bool),
            "switch_reason": reasons, "switch_signature": ev.signature, "fold_offset": offset,
            "rod_load": {f: (bool(rl[f]) if f == "meets_api618" else float(rl[f])) for f in ROD_LOAD_FIELDS},
            "info": info}
