r"""Compliant contact of the crosshead shoe with its lower and upper guide.

Lower guide surface at ``y = −d`` (where the sunk crosshead rests), upper guide at
``y = −d + c`` (``c`` the ``guide_clearance``). Penetrations (positive in contact)::

    δ_lower = −d − y3,        δ_upper = y3 − (−d + c)

Each contact force follows the continuous law of the Hertz-type family (all with
``F = K δⁿ (1 + χ δ̇ / δ̇⁻)``, δ̇⁻ the approach speed at the start of the impact):

* ``lankarani-nikravesh``: χ = 3 (1 − e²) / 4 (Lankarani & Nikravesh 1990; restitution near 1);
* ``flores``:              χ = 8 (1 − e) / (5 e)  (Flores et al. 2011; any restitution).

The force is clipped at zero (a guide never pulls). The approach speed δ̇⁻ is a memory
state. Out of contact it follows δ̇ exactly: its rate is fed forward with δ̈ and any initial
difference decays with the time constant ``MEMORY_TIME_CONSTANT``,
``v̇_mem = s(δ) (δ̈ + (δ̇ − v_mem) / τ)``. The switch ``s`` goes from 1 to 0 smoothly over a band
of ``CONTACT_BAND`` of penetration *centred on* δ = 0, so the memory freezes at the approach
speed of δ = 0 itself: with δ̈ nearly constant across the band the symmetric switch integrates
to exactly the speed at its centre (error of order δ̈² b² / δ̇³, below 1e-5 relative for the
default machine). Tracking alone (no feed-forward) would lag the approach speed by τ δ̈, a few
per cent for slow re-impacts. Impacts slower than ``contact_min_speed`` use that floor (for
them the laws' damping term is negligible).

Optional Coulomb friction on the shoe, smoothed: ``F_f = −μ (F_lower + F_upper) tanh(ẋ3 / v_ε)``.

Defaults (``data/params/default.toml``): n = 1.5 (Hertz-type exponent used by Flores et al.
2010 for the slider in a clearance guide), K chosen so that the peak guide load of the default
machine (≈ 2.5 kN) presses the shoe ≈ 9 µm into the guide, a small fraction of a 0.2 mm
clearance (a babbitt-lined shoe on an oil film), restitution e = 0.5 (oil-lubricated impacts
lose much of their energy in the squeeze film).
"""

from __future__ import annotations

from ..backend import ops

#: penetration band [m], centred on δ = 0, over which the impact-speed memory switches from following to frozen
CONTACT_BAND = 1e-8
#: time constant [s] with which an initial memory error decays out of contact
MEMORY_TIME_CONSTANT = 2e-5
#: smoothing speed [m/s] of the friction law's tanh
FRICTION_SPEED = 1e-3


def hysteresis_factor(law: str, e):
    """χ of the contact law ``law`` at restitution ``e`` (module doc)."""
    if law == "lankarani-nikravesh":
        return 3.0 * (1.0 - e * e) / 4.0
    if law == "flores":
        return 8.0 * (1.0 - e) / (5.0 * e)
    raise ValueError(f"unknown contact law {law!r}")


def penetrations(y3, p):
    """(δ_lower, δ_upper) [m] of the crosshead at height ``y3`` (module doc)."""
    d, c = p["subsidence"], p["guide_clearance"]
    return -d - y3, y3 - (-d + c)


#: floor of the base of δ^n (keeps every derivative of the power finite out of contact)
_TINY = 1e-30


def _positive_power(delta, n, xp):
    """δ^n for δ > 0, 0 otherwise — with finite derivatives of every order everywhere.

    ``fmax(δ, 0)^n`` would do for the value, but its second derivative at δ ≤ 0 is
    0 · ∞ = NaN (n (n−1) 0^(n−2) times the zero slope of fmax), which poisons automatic
    differentiation (sensitivities, Jacobians of Jacobians). Here the power is taken of
    max(δ, 1e-30) and switched off by a selection, whose derivatives are exactly zero.
    """
    return xp.where(delta > 0.0, xp.power(xp.fmax(delta, _TINY), n), 0.0 * delta)


def contact_force(delta, delta_dot, v_mem, p):
    """Normal force of one guide [N] (≥ 0) and its dissipative part.

    Parameters
    ----------
    delta, delta_dot
        Penetration [m] and its rate [m/s].
    v_mem
        Impact-speed memory state [m/s] (approach speed at the start of contact).
    p
        Mapping with ``contact_law``, ``contact_stiffness``, ``contact_exponent``,
        ``restitution``, ``contact_min_speed``.

    Returns
    -------
    (F, F_damping)
        Total force (clipped at 0) and the part proportional to δ̇ (for the dissipation).
    """
    xp = ops(delta, delta_dot, v_mem, p)
    k, n = p["contact_stiffness"], p["contact_exponent"]
    chi = hysteresis_factor(p["contact_law"], p["restitution"])
    elastic = _positive_power(delta, n, xp) * k
    v_ref = xp.fmax(v_mem, p["contact_min_speed"])
    damping = elastic * chi * delta_dot / v_ref
    total = elastic + damping
    force = xp.fmax(total, 0.0)
    # the part of the (clipped) force that dissipates: the damping term, unless clipped
    f_damp = xp.where(total > 0.0, damping, -elastic)
    return force, f_damp


def contact_energy(delta, p):
    """Elastic energy stored in one contact, K δ^(n+1) / (n + 1) [J] for δ > 0."""
    xp = ops(delta, p)
    n = p["contact_exponent"]
    return p["contact_stiffness"] * _positive_power(delta, n + 1.0, xp) / (n + 1.0)


def memory_rate(delta, delta_dot, delta_ddot, v_mem):
    """d v_mem / dt: follow δ̇ out of contact, hold inside (module doc).

    Parameters
    ----------
    delta, delta_dot, delta_ddot
        Penetration [m] and its first and second time derivatives.
    v_mem
        The memory state [m/s].
    """
    xp = ops(delta, delta_dot, delta_ddot, v_mem)
    # s = 1 for δ <= −band/2, 0 for δ >= band/2, C¹ smoothstep in between
    z = xp.fmin(xp.fmax(0.5 - delta / CONTACT_BAND, 0.0), 1.0)
    out = z * z * (3.0 - 2.0 * z)
    return out * (delta_ddot + (delta_dot - v_mem) / MEMORY_TIME_CONSTANT)


def friction_force(normal_total, x3_dot, p):
    """Smoothed Coulomb friction on the crosshead shoe along x [N]."""
    xp = ops(normal_total, x3_dot, p)
    return -p["guide_friction"] * normal_total * xp.tanh(x3_dot / FRICTION_SPEED)
