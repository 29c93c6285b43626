"""Four-phase polytropic gas cycle and the gas force on the piston (paper Eq 11).

Single-acting (the paper): one working chamber at the head end (toward +x). With piston
travel ``u`` from the head-end dead centre, stroke ``S`` and clearance length ``S0``::

    expansion, then suction      (crosshead moving away from the head end):
        p = max( p_out (S0 / (S0 + u))^m ,  p_in )
    compression, then discharge  (crosshead moving toward the head end):
        p = min( p_in ((S + S0) / (S0 + u))^m ,  p_out )

With d = 0 the halves are θ ∈ [0, π) and [π, 2π) and S = 2r, exactly Eq 11. With subsidence the
halves start at the true dead centres θ_H, θ_C and S, u are measured between them (see
:func:`~xh_dae.physics.kinematics.piston_travel`), which keeps p continuous at all four phase
changes; the change from Eq 11 is of order d²/(l S0).

Double-acting (beyond the paper): a crank-end chamber with its own clearance length works on
the annulus (piston area minus rod area), its phases shifted by π (it expands while the head
end compresses). The gas force on the piston-rod assembly, positive toward the crank (−x)::

    F_h = A (p_he − p_back) − (A − A_rod)(p_ce − p_back)

which for a single-acting cylinder is the paper's ``F_h = A (p − p_back)``.

Measured pressure: when the parameter set carries a ``pressure_card``
(:class:`~xh_dae.physics.pressure_card.PressureCard`), :func:`cylinder_pressures` returns the
card's pressures at θ instead of the polytropic cycle (the crank end's from its ``p_crank``
column if double-acting), and everything downstream — gas force, rod load, jump angles, the
DAE — uses them through this one function.
"""

from __future__ import annotations

import math

from ..backend import ops
from .kinematics import DeadCentres, dead_centres, head_end_expanding


def piston_area(p) -> float:
    """Piston area A = π bore² / 4 [m²]."""
    return math.pi * p["bore"] ** 2 / 4.0


def rod_area(p) -> float:
    """Piston-rod cross-section A_rod = π D² / 4 [m²]."""
    return math.pi * p["rod_diameter"] ** 2 / 4.0


def chamber_pressure(travel, expanding, stroke, clearance, p):
    """Pressure in one working chamber [Pa] (Eq 11).

    Parameters
    ----------
    travel
        Piston travel from this chamber's own dead centre (0 = smallest volume) [m].
    expanding
        Boolean (array or CasADi expression): true in the expansion/suction half.
    stroke, clearance
        Stroke S and clearance length S0 of this chamber [m].
    p
        Mapping with ``suction_pressure``, ``discharge_pressure``, ``polytropic_exponent``.
    """
    xp = ops(travel, expanding, stroke, p)
    p_in, p_out, m = p["suction_pressure"], p["discharge_pressure"], p["polytropic_exponent"]
    vol = clearance + travel
    p_exp = xp.fmax(p_out * xp.power(clearance / vol, m), p_in)
    p_cmp = xp.fmin(p_in * xp.power((stroke + clearance) / vol, m), p_out)
    return xp.where(expanding, p_exp, p_cmp)


def cylinder_pressures(theta, x3, p, dc: DeadCentres | None = None):
    """Head-end and crank-end pressures [Pa] at crank angle θ and crosshead position x3.

    Returns
    -------
    (p_he, p_ce)
        ``p_ce`` is the scalar ``back_pressure`` for a single-acting cylinder.

    With a ``pressure_card`` in ``p`` the pressures are the card's at θ (module doc); ``x3`` is
    then not used.
    """
    card = p.get("pressure_card")
    if card is not None:
        p_he, p_ce = card.pressures(theta)
        return p_he, (p_ce if p["double_acting"] else p["back_pressure"])
    dc = dead_centres(p) if dc is None else dc
    expanding = head_end_expanding(theta, p, dc)
    stroke = dc.stroke
    u = dc.x_head - x3
    p_he = chamber_pressure(u, expanding, stroke, p["clearance_length"], p)
    if not p["double_acting"]:
        return p_he, p["back_pressure"]
    crank_expanding = ops(theta, p).logical_not(expanding)
    p_ce = chamber_pressure(x3 - dc.x_crank, crank_expanding, stroke,
                            p["crank_end_clearance_length"], p)
    return p_he, p_ce


def gas_force(p_he, p_ce, p):
    """Gas force on the piston-rod assembly, positive toward the crank [N] (see module doc)."""
    a, a_rod, pb = piston_area(p), rod_area(p), p["back_pressure"]
    if not p["double_acting"]:
        return a * (p_he - pb)
    return a * (p_he - pb) - (a - a_rod) * (p_ce - pb)
