r"""The compressor's crank–conrod–crosshead train as a constrained-mechanism DAE.

Coordinates ``q = (θ, φ, x3, y3, q_1..q_N)``: crank angle, conrod angle, crosshead position
along and across the guide, and the Rayleigh–Ritz coordinates of the piston rod
(:mod:`~xh_dae.physics.rod_modal`). Holonomic constraints (their multipliers, with the signs
chosen so that each is a force users want to see):

================  ===================================  =========================================
constraint        g(q, t) = 0                          multiplier
================  ===================================  =========================================
``drive``         θ_d(t) − θ                           drive torque on the crank [N m]
``conrod_x``      r cos θ + l cos φ − x3               conrod force on the crosshead along +x [N]
``conrod_y``      r sin θ − l sin φ − y3               conrod force on the crosshead along +y [N]
``guide``         −(y3 + d)        (bilateral only)    guide normal force on the crosshead, up [N]
``rod_tip``       q_1 − y3         (N ≥ 1)             rod-tip force on the crosshead, up [N]
================  ===================================  =========================================

The drive θ_d(t) is ω t (constant speed, the paper's and the default) or, with a
:class:`~xh_dae.physics.drive.SpeedProfile` (``drive=``, a structural option like the pressure
card: its two numbers are constants of the equations), the slowly varying speed of
:mod:`~xh_dae.physics.drive` about the mean ω of ``speed_rpm``; or, with a
:class:`~xh_dae.physics.drive.SplineDrive`, the angle a keyphasor measured, in record time
``t + drive_time`` (``drive_time`` a parameter of that model only).

The loop closure carries the crosshead's vertical position y3, so the subsidence is *where the
guide is*: bilateral mode holds y3 = −d exactly (the paper's model), contact mode lets the
crosshead move between a lower guide at y = −d and an upper guide at y = −d + c through compliant
contacts (:mod:`~xh_dae.physics.contact`).

Inertia: the horizontal reciprocating mass ``m3`` on x3; the vertical crosshead mass ``m_c`` on
y3; the rod's distributed mass through its modal mass matrix (its tip moves with y3, so it adds to
the vertical inertia); the conrod is massless and the crank is driven (at constant speed by
default, as in the paper). Forces: the gas force −F_h on x3 (:mod:`~xh_dae.physics.gas`, the same code as the
quasi-static model), the guide contacts and optional friction, optional gravity, and the rod.

Rod: with N ≥ 1 functions, the rod's kinetic and strain energies (depending on the free length
L(x3) of Eq 10) enter through Lagrange's equations, with stiffness-proportional damping
``−β K(L) q̇`` (β = 2 ζ / ω_1 at L0). With N = 0 the rod is the paper's static law: the force
``−3 E I y3 / L(x3)³`` on y3 (for y3 = −d exactly Eq 8's F_v), without the axial reaction a
consistent energy would add (≈ 0.1 N for the default machine) — so that bilateral N = 0 is the
quasi-static model of the paper to round-off.

Energy bookkeeping (``energy=True``) adds quadrature states for the drive work, gas work and
the dissipation of the contacts, the rod damping and friction, so the balance
``W_drive + W_gas = Δ(T + U) + D`` can be checked.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import UsageError
from ..parameters import SPECS
from ..physics import contact as contact_law
from ..physics.forces import quasi_static_forces
from ..physics.gas import cylinder_pressures, gas_force
from ..physics.kinematics import conrod_rates, crank_speed, crosshead_kinematics, dead_centres
from ..physics.rod import bending_stiffness, rod_length, rod_length_at_tdc
from ..physics.rod_modal import (BETA_L_CLAMPED_PINNED, mass_per_length, ritz_basis,
                                 tip_held_eigenvalues)
from ..solvers import Mechanism, MechanismDAE

log = logging.getLogger(__name__)

GUIDES = ("contact", "bilateral")

#: parameters that change the structure of the equations (not symbolic inputs); a pressure card
#: is structural too but kept in its own field of :class:`Structure`; monitoring levels (kind
#: ``"level"``) are neither inputs nor structure: no model sees them
STRUCTURAL = tuple(k for k, s in SPECS.items() if s.kind in ("bool", "choice"))


@dataclass(frozen=True)
class Structure:
    """What fixes the equations of a compressor DAE (a cache key for built models)."""

    guide: str
    rod_modes: int
    energy: bool
    switches: tuple  # (name, value) of the structural parameters
    pressure_card: object = None  # its values are constants of the equations (one library per card)
    drive: object = None  # a SpeedProfile (None: constant speed, the default model unchanged)

    @property
    def name(self) -> str:
        sw = "-".join(f"{v}" for _, v in self.switches)
        card = f"_card{self.pressure_card.digest[:12]}" if self.pressure_card is not None else ""
        drive = f"_{self.drive.name}" if self.drive is not None else ""
        return f"compressor_{self.guide}_n{self.rod_modes}{'_e' if self.energy else ''}_{sw}{card}{drive}"


def structure_of(params, guide: str = "contact", rod_modes: int = 4, energy: bool = False,
                 drive=None) -> Structure:
    """The :class:`Structure` of a model for ``params`` and the structural options.

    ``drive``: a :class:`~xh_dae.physics.drive.SpeedProfile`, or None for constant speed; a
    profile with zero swing is constant speed too (the default model and its compiled code).
    """
    if guide not in GUIDES:
        raise UsageError(f"unknown guide model {guide!r}", f"use one of: {', '.join(GUIDES)}")
    if int(rod_modes) < 0 or int(rod_modes) > 12:
        raise UsageError(f"--rod-modes {rod_modes} is out of range", "use 0 (static rod) to 12")
    return Structure(guide, int(rod_modes), bool(energy),
                     tuple((k, params[k]) for k in STRUCTURAL), params.get("pressure_card"),
                     drive if drive is not None and getattr(drive, "fraction", 1) > 0 else None)


def _numeric_names() -> list[str]:
    return [k for k, s in SPECS.items() if s.kind == "float"]


def build_mechanism(structure: Structure) -> Mechanism:
    """Declare the compressor mechanism of :class:`Structure` (module doc) with the builder."""
    mech = Mechanism(structure.name)
    p = {name: mech.add_parameter(name, unit=SPECS[name].unit) for name in _numeric_names()}
    p.update(dict(structure.switches))
    n_rod = structure.rod_modes
    names = ["theta", "phi", "x3", "y3"] + [f"q{i + 1}" for i in range(n_rod)]
    q, v, a = mech.add_coordinates(*names)
    th, phi, x3, y3 = q[0], q[1], q[2], q[3]
    vx3, vy3 = v[2], v[3]
    t = mech.t
    r, l, d = p["crank_radius"], p["conrod_length"], p["subsidence"]
    w = crank_speed(p)
    m3, mc = p["reciprocating_mass"], p["crosshead_mass"]
    grav = p["gravity"]
    dc = dead_centres(p)

    # ---- constraints (multiplier = the force named in the module table)
    t_drive = t
    if getattr(structure.drive, "absolute_time", False):  # a measured drive: record time = t + drive_time
        t_drive = t + mech.add_parameter("drive_time", default=0.0, unit="s")
    theta_d = structure.drive.angle(t_drive, w) if structure.drive is not None else w * t
    lam_drive = mech.add_constraint("drive", theta_d - th)
    lam_x = mech.add_constraint("conrod_x", r * ca.cos(th) + l * ca.cos(phi) - x3)
    lam_y = mech.add_constraint("conrod_y", r * ca.sin(th) - l * ca.sin(phi) - y3)
    lam_guide = mech.add_constraint("guide", -(y3 + d)) if structure.guide == "bilateral" else None

    # ---- rod
    length = rod_length(x3, p, dc)
    ei = bending_stiffness(p)
    T = 0.5 * m3 * vx3 ** 2 + 0.5 * mc * vy3 ** 2
    U = mc * grav * y3
    if n_rod >= 1:
        qr, vr = q[4:], v[4:]
        basis = ritz_basis(n_rod)
        rho_a = mass_per_length(p)
        m_hat, k_hat = ca.DM(basis.mass), ca.DM(basis.stiffness)
        T += 0.5 * rho_a * length * ca.bilin(m_hat, vr, vr)
        u_rod = 0.5 * ei / length ** 3 * ca.bilin(k_hat, qr, qr)
        U += u_rod + rho_a * grav * length * ca.dot(ca.DM(basis.load), qr)
        lam_tip = mech.add_constraint("rod_tip", qr[0] - y3)
        # stiffness-proportional damping, β = 2 ζ / ω_1 (tip-held first mode at L0)
        omega1 = _first_mode_symbolic(p, n_rod)
        beta = 2.0 * p["rod_damping_ratio"] / omega1
        f_damp = -beta * (ei / length ** 3) * ca.mtimes(k_hat, vr)
        for i in range(n_rod):
            mech.add_force(f_damp[i], f"q{i + 1}")
        p_rod_damp = -ca.dot(f_damp, vr)
        f_tip = lam_tip
    else:
        f_tip = -3.0 * ei * y3 / length ** 3  # paper's static law on y3 (module doc)
        mech.add_force(f_tip, "y3")
        p_rod_damp = 0.0
    mech.add_lagrangian(T, U)

    # ---- gas (a pressure card, if any, replaces the polytropic cycle inside cylinder_pressures)
    p["pressure_card"] = structure.pressure_card
    p_he, p_ce = cylinder_pressures(th, x3, p, dc)
    f_h = gas_force(p_he, p_ce, p)
    mech.add_force(-f_h, "x3")

    # ---- guide
    zeros = ca.SX(0)
    if structure.guide == "contact":
        dl, du = contact_law.penetrations(y3, p)
        dl_dot, du_dot = -vy3, vy3
        mem_l = mech.add_state("v_mem_lower", initial=0.0)
        mem_u = mech.add_state("v_mem_upper", initial=0.0)
        ay3 = a[3]
        mech.set_state_rhs("v_mem_lower", contact_law.memory_rate(dl, dl_dot, -ay3, mem_l))
        mech.set_state_rhs("v_mem_upper", contact_law.memory_rate(du, du_dot, ay3, mem_u))
        f_low, fd_low = contact_law.contact_force(dl, dl_dot, mem_l, p)
        f_up, fd_up = contact_law.contact_force(du, du_dot, mem_u, p)
        mech.add_force(f_low - f_up, "y3")
        f_fric = contact_law.friction_force(f_low + f_up, vx3, p)
        mech.add_force(f_fric, "x3")
        f_n = f_low - f_up
        u_contact = contact_law.contact_energy(dl, p) + contact_law.contact_energy(du, p)
        d_contact = fd_low * dl_dot + fd_up * du_dot
        p_fric = f_fric * vx3
    else:
        f_low = ca.fmax(lam_guide, 0.0)
        f_up = ca.fmax(-lam_guide, 0.0)
        f_n = lam_guide
        u_contact = zeros
        d_contact = zeros
        p_fric = zeros

    # ---- outputs
    sphi, cphi = ca.sin(phi), ca.cos(phi)
    outs = {
        "p_he": p_he, "F_h": f_h, "L": length, "F_rod_tip": f_tip, "F_lower": f_low,
        "F_upper": f_up, "F_n": f_n, "F_x": lam_x, "F_r23": lam_x * cphi - lam_y * sphi,
        "F_conrod_transverse": lam_x * sphi + lam_y * cphi, "drive_torque": lam_drive,
    }
    if p["double_acting"]:
        outs["p_ce"] = p_ce
    if structure.energy:
        p_drive = lam_drive * (structure.drive.speed(t_drive, w) if structure.drive is not None else w)
        p_gas = -f_h * vx3
        for name, rate in (("W_drive", p_drive), ("W_gas", p_gas), ("D_contact", d_contact),
                           ("D_rod", p_rod_damp), ("W_friction", p_fric)):
            mech.add_state(name, rhs=rate, initial=0.0)
        outs.update({"T": T, "U": U, "U_contact": u_contact})
    for k, e in outs.items():
        mech.add_output(k, e)
    return mech


def _first_mode_symbolic(p, n_rod: int):
    """ω_1 of the tip-held rod at L0, (λ_N / L0²) sqrt(EI / ρA), as an expression of the parameters.

    λ_N is the basis's dimensionless first tip-held eigenvalue (→ (βL)² = 15.418 as N grows);
    for N = 1 (no interior function) the clamped–pinned closed form (βL)² is used.
    """
    lam = tip_held_eigenvalues(n_rod)[0] if n_rod >= 2 else BETA_L_CLAMPED_PINNED ** 2
    length0 = rod_length_at_tdc(p)
    return lam / length0 ** 2 * ca.sqrt(bending_stiffness(p) / mass_per_length(p))


@functools.lru_cache(maxsize=16)
def _built(structure: Structure) -> MechanismDAE:
    log.info("building the compressor DAE %s", structure.name)
    return build_mechanism(structure).build()


def structure_dae(structure: Structure) -> MechanismDAE:
    """The built DAE of a model structure (cached in the process; code cached on disk).

    For code that holds a :class:`Structure` rather than a parameter set (the sensitivity sweep
    builds its sensitivity DAE and output-rate Functions on it).
    """
    return _built(structure)


def compressor_dae(params, guide: str = "contact", rod_modes: int = 4, energy: bool = False,
                   drive=None) -> MechanismDAE:
    """The built DAE for ``params``' structure (cached in the process; code cached on disk)."""
    return _built(structure_of(params, guide, rod_modes, energy, drive))


@dataclass
class InitialState:
    """Initial positions and velocities by coordinate name, and extra states."""

    q: dict
    v: dict
    aux: dict = field(default_factory=dict)


def quasi_static_start(params, structure: Structure, theta0: float = 0.0) -> InitialState:
    """Initial values on the quasi-static solution at crank angle ``theta0``.

    The crosshead starts on the guide the quasi-static normal force presses it against (in
    contact mode, sunk into it by the static penetration), the rod in its static shape
    (interior coordinates zero: the static tip-load shape decouples), all velocities from the
    exact kinematics with the crosshead moving along the guide.
    """
    p = params
    th = np.array([theta0])
    k = crosshead_kinematics(th, p)
    d, c = p["subsidence"], p["guide_clearance"]
    if structure.guide == "contact":
        fn = float(quasi_static_forces(th, p).F_n[0])
        pen = (abs(fn) / p["contact_stiffness"]) ** (1.0 / p["contact_exponent"])
        y3 = -d - pen if fn >= 0 else -d + c + pen
    else:
        y3 = -d
    r, l = p["crank_radius"], p["conrod_length"]
    sphi = (r * math.sin(theta0) - y3) / l
    phi = math.asin(sphi)
    x3 = r * math.cos(theta0) + l * math.cos(phi)
    phid, _ = conrod_rates(th, p)
    w = crank_speed(p)
    q = {"theta": theta0, "phi": phi, "x3": x3, "y3": y3}
    v = {"theta": w, "phi": float(phid[0]), "x3": float(k.v3[0]), "y3": 0.0}
    for i in range(structure.rod_modes):
        q[f"q{i + 1}"] = y3 if i == 0 else 0.0
        v[f"q{i + 1}"] = 0.0
    return InitialState(q, v)


def parameter_values(params) -> dict:
    """The numeric parameter values the DAE takes as inputs (SI)."""
    return {k: float(params[k]) for k in _numeric_names()}
