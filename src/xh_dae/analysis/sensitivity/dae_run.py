r"""One DAE simulation of a sensitivity sweep point: the model, its output window and its event signals.

The pieces :func:`~xh_dae.analysis.sensitivity.dae_point.dae_point` assembles: the compressor DAE
(:mod:`xh_dae.models.compressor_dae`) and its sensitivity DAE w.r.t. the swept parameter k
(:class:`~xh_dae.solvers.SensitivityDAE`), the output times around the last revolution
(:func:`output_window`), one integration on them (:func:`simulate`), and the event signals with
their exact time derivatives and their sensitivities at the output times (:func:`signals`,
:func:`signal_sensitivities`).

The simulation
--------------
One IDAS integration from the quasi-static start at θ = 0 (:func:`~xh_dae.models.compressor_dae.quasi_static_start`,
the start of :class:`~xh_dae.models.dynamic.DynamicModel`) over ``cycles`` revolutions (default 3:
the start-up transient of rod and contacts has decayed by the last one). Output points only around
the last revolution: the times t_m = (2π(cycles − 1) + m Δ)/ω, Δ = 2π/``points_per_rev``, for the
revolution itself plus a margin on each side (and, for the contact guide, a quarter revolution
more, so that the impact completing a jump that lifts off late in the revolution is seen). Unlike
``DynamicModel.simulate`` the revolutions are not restarted one by one, so angles differ from
``xh-sim``'s by the integration error, not more.

Compiled code
-------------
The DAE and its sensitivity DAE are compiled once (C code cached on disk by a hash of the model,
:mod:`xh_dae.solvers.compile`); every other process — each Dask worker — builds the model, finds the
``.so`` by its hash and loads it. Each point reports in ``info`` whether its integrations ran
compiled code and how many libraries its process compiled (should be 0 in workers) and reused.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...models.compressor_dae import (
    compressor_dae,
    parameter_values,
    quasi_static_start,
    structure_dae,
    structure_of,
)
from ...parameters import load_parameter_set
from ...physics.contact import contact_force, penetrations
from ...physics.kinematics import crank_speed
from ...solvers import SensitivityDAE

TWO_PI = 2.0 * math.pi

#: output points beyond each end of the reported revolution (besides the phase-shift margin)
EXTRA = 2

#: extra output window after the revolution for the contact guide (the impact ending a late jump)
CONTACT_TAIL = 0.25 * TWO_PI


@functools.lru_cache(maxsize=16)
def _sensitivity_dae(structure, param: str):
    """The compressor DAE of ``structure`` augmented with its sensitivities w.r.t. ``param`` (per process)."""
    return SensitivityDAE(structure_dae(structure), [param])


@functools.lru_cache(maxsize=16)
def output_rate_function(structure, name: str):
    """``(t, x, z, p) -> d(output name)/dt`` along the DAE of ``structure``, exact, and its directional derivative.

    ẏ = ∂y/∂t + ∂y/∂x ẋ + ∂y/∂z ż, with ẋ the ODE right-hand side and ż from the derivative of
    the algebraic equations along the solution, ż = −(∂alg/∂z)⁻¹ (∂alg/∂t + ∂alg/∂x ẋ).

    Returns
    -------
    (rate, rate_sens)
        ``rate(t, x, z, p)`` and ``rate_sens(t, x, z, p, Sx, Sz, dp)`` = ∂ẏ/∂x Sx + ∂ẏ/∂z Sz + ∂ẏ/∂p dp.
    """
    dae = structure_dae(structure)
    t, x, z, p = dae.t, dae.x, dae.z, dae.p
    y = dae.output_function(t, x, z, p)[dae.output_names.index(name)]
    tx, dtx = ca.vertcat(t, x), ca.vertcat(1, dae.ode)
    parts = ca.Function("rate_parts", [t, x, z, p],
                        [ca.jacobian(dae.alg, z), ca.jtimes(dae.alg, tx, dtx), ca.jtimes(y, tx, dtx),
                         ca.jacobian(y, z)])
    T, X, Z, P = (ca.MX.sym(n, m) for n, m in (("t", 1), ("x", dae.nx), ("z", dae.nz), ("p", dae.np)))
    jz, r, ytx, yz = parts(T, X, Z, P)
    ydot = ytx + ca.mtimes(yz, -ca.solve(jz, r))
    SXs, SZs, DP = ca.MX.sym("Sx", dae.nx), ca.MX.sym("Sz", dae.nz), ca.MX.sym("dp", dae.np)
    dydot = ca.jtimes(ydot, ca.vertcat(X, Z, P), ca.vertcat(SXs, SZs, DP))
    return (ca.Function(f"rate_{name}", [T, X, Z, P], [ydot]),
            ca.Function(f"rate_sens_{name}", [T, X, Z, P, SXs, SZs, DP], [dydot]))


@functools.lru_cache(maxsize=64)
def _parameter_partials(fixed: tuple, param: str) -> dict:
    k, y3 = ca.SX.sym(param), ca.SX.sym("y3")
    p = dict(fixed)
    k0 = p[param]
    p[param] = k
    dl, du = penetrations(y3, p)
    f = ca.Function("partials", [k, y3], [ca.jacobian(crank_speed(p), k), ca.jacobian(dl, k), ca.jacobian(du, k)])
    w_k, dl_k, du_k = (float(v) for v in f(k0, 0.0))
    return {"omega_k": w_k, "lower_k": dl_k, "upper_k": du_k}


def parameter_partials(params, param: str) -> dict:
    """``omega_k`` = ∂ω/∂k, ``lower_k``/``upper_k`` = ∂δ/∂k of the lower/upper penetration at fixed y3."""
    fixed = tuple(sorted((n, v) for n, v in dict(params).items()))
    return _parameter_partials(fixed, param)


@functools.lru_cache(maxsize=8)
def contact_law_is_sensitivity_safe(exponent: float) -> bool:
    """False if the contact law's second derivative is NaN out of contact (the sensitivity Jacobian needs it).

    The Jacobian of the sensitivity DAE contains second derivatives of the contact force. With
    F = K fmax(δ, 0)ⁿ and n < 2 the second derivative of δⁿ is infinite at δ = 0, and CasADi
    multiplies it by the zero derivative of fmax out of contact: 0 · ∞ = NaN, so IDAS fails at the
    first step (IDA_CONV_FAIL at t = 0) whenever one guide is open.
    """
    d, dd, vm = ca.SX.sym("delta"), ca.SX.sym("delta_dot"), ca.SX.sym("v_mem")
    p = {**load_parameter_set("default").to_dict(), "contact_exponent": float(exponent)}
    f, _ = contact_force(d, dd, vm, p)
    g = ca.jacobian(ca.jacobian(f, d), d)
    val = float(ca.Function("f2", [d, dd, vm], [g])(-1e-6, -1e-3, -1e-2))
    return math.isfinite(val)


@dataclass
class Window:
    """The output times of a point: around the last revolution, fixed for its FD runs.

    Attributes
    ----------
    t
        Output times [s].
    omega
        Nominal crank speed [rad/s].
    theta0
        Crank angle of the start of the reported revolution, 2π (cycles − 1) [rad].
    core
        Indices of the nominal revolution's own points (angles 0, Δ, ..., 2π).
    """

    t: np.ndarray
    omega: float
    theta0: float
    core: slice


def output_window(omega: float, cycles: int, points_per_rev: int, guide: str, phase_margin: float = 0.0) -> Window:
    """Output times around the last revolution (module doc).

    Parameters
    ----------
    phase_margin
        Largest crank-angle shift [rad] of the revolution's ends at k ± h (a speed sweep).
    """
    dth = TWO_PI / points_per_rev
    lo = EXTRA + math.ceil(phase_margin / dth)
    hi = lo + (math.ceil(CONTACT_TAIL / dth) if guide == "contact" else 0)
    m = np.arange(-lo, points_per_rev + hi + 1)
    theta0 = TWO_PI * (cycles - 1)
    return Window((theta0 + dth * m) / omega, omega, theta0, slice(lo, lo + points_per_rev + 1))


@dataclass
class Run:
    """One simulation on a point's output window.

    Attributes
    ----------
    t, omega
        Output times [s] and this run's crank speed [rad/s].
    theta0
        2π (cycles − 1) [rad].
    sol
        :class:`~xh_dae.solvers.MechanismSolution`.
    pv
        The full parameter vector of the DAE Functions (with the Baumgarte rate).
    sens
        :class:`~xh_dae.solvers.Sensitivities` (one parameter) or ``None``.
    """

    t: np.ndarray
    omega: float
    theta0: float
    sol: object
    pv: np.ndarray
    sens: object = None

    def angle(self, t) -> np.ndarray:
        """Crank angle [rad] relative to the start of the reported revolution at times ``t``."""
        return self.omega * np.asarray(t, dtype=float) - self.theta0


def simulate(params, window: Window, guide: str, rod_modes: int, rtol: float, atol: float, compiled="auto",
             sensitivity_wrt: str | None = None, guess=None, **idas_options):
    """Simulate the DAE for ``params`` on ``window``'s output times; with sensitivities w.r.t. ``sensitivity_wrt``.

    Parameters
    ----------
    guess
        Initial guess (q, v) by coordinate name; default the quasi-static start for ``params``.

    Returns
    -------
    (Run, guess)
    """
    structure = structure_of(params, guide, rod_modes)
    if guess is None:
        ini = quasi_static_start(params, structure)
        guess = (ini.q, ini.v)
    q0, v0 = guess
    omega = crank_speed(params)
    dae = compressor_dae(params, guide, rod_modes)
    pv = dae.parameter_vector(parameter_values(params))
    opts = dict(rtol=rtol, atol=atol, compiled=compiled, fixed=("theta",), **idas_options)
    if sensitivity_wrt is None:
        sol = dae.solve(window.t, q0, v0, pv, t0=0.0,
                        crank_angle_deg=lambda t: math.degrees(math.fmod(omega * t, TWO_PI)), **opts)
        return Run(window.t, omega, window.theta0, sol, pv), guess
    sol, sens = _sensitivity_dae(structure, sensitivity_wrt).solve(window.t, q0, v0, pv, t0=0.0, **opts)
    return Run(window.t, omega, window.theta0, sol, pv, sens), guess


def _txzp(run: Run):
    sol = run.sol
    X = np.concatenate([sol.q, sol.v, sol.aux], axis=1).T
    Z = np.concatenate([sol.a, sol.lam], axis=1).T
    return sol.t.reshape(1, -1), X, Z, np.repeat(run.pv.reshape(-1, 1), sol.t.size, axis=1)


def signals(run: Run, structure, guide: str, params) -> dict:
    """Event signals and their exact time derivatives at the output times.

    Returns
    -------
    dict
        bilateral: ``{"F_n": (g, ġ)}``; contact: ``{"lower": (δ, δ̇), "upper": (δ, δ̇)}``.
    """
    sol = run.sol
    if guide == "bilateral":
        rate, _ = output_rate_function(structure, "F_n")
        fdot = np.asarray(rate.map(sol.t.size)(*_txzp(run)), dtype=float).ravel()
        return {"F_n": (sol["F_n"], fdot)}
    iy = sol.coordinate_names.index("y3")
    y3, vy3 = sol.q[:, iy], sol.v[:, iy]
    lower, upper = -params["subsidence"], -params["subsidence"] + params["guide_clearance"]
    return {"lower": (lower - y3, -vy3), "upper": (y3 - upper, vy3)}


def signal_sensitivities(run: Run, structure, guide: str, params, param: str) -> dict:
    """∂g/∂k and ∂ġ/∂k at the output times (fixed times), like :func:`signals`."""
    sol, S = run.sol, run.sens
    if guide == "bilateral":
        _, rate_sens = output_rate_function(structure, "F_n")
        n = sol.t.size
        SXh = np.concatenate([S.q[:, :, 0], S.v[:, :, 0], S.aux[:, :, 0]], axis=1).T
        SZh = np.concatenate([S.a[:, :, 0], S.lam[:, :, 0]], axis=1).T
        dp = np.zeros((run.pv.size, n))
        dp[list(sol.parameters).index(param)] = 1.0
        dfdot = np.asarray(rate_sens.map(n)(*_txzp(run), SXh, SZh, dp), dtype=float).ravel()
        return {"F_n": (np.asarray(S.outputs["F_n"][:, 0], dtype=float), dfdot)}
    part = parameter_partials(params, param)
    iy = sol.coordinate_names.index("y3")
    sy, sv = S.q[:, iy, 0], S.v[:, iy, 0]
    return {"lower": (part["lower_k"] - sy, -sv), "upper": (part["upper_k"] + sy, sv)}
