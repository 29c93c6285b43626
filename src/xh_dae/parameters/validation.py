"""Checks a resolved parameter set must pass before any model sees it.

Each failed check raises one :class:`~xh_dae.errors.ParameterError` (exit code 2) whose message
names the parameter, its value, what is wrong, and the fix.
"""

from __future__ import annotations

import math

from ..errors import ParameterError
from ..physics.pressure_card import PressureCard
from .schema import SPECS, spec


def check_types(values: dict) -> dict:
    """Coerce and type-check every value against its :class:`ParameterSpec`; return a new dict."""
    out = {}
    for k, v in values.items():
        s = SPECS.get(k)
        if s is None:
            spec(k)  # raises with suggestions
        if v is None:
            if not s.optional:
                raise ParameterError(f"parameter {k!r} has no value", f"give {k} a value")
            out[k] = None
            continue
        if s.kind == "bool":
            if not isinstance(v, bool):
                raise ParameterError(f"parameter {k!r} must be true or false, got {v!r}",
                                     f"write {k} = true or {k} = false")
            out[k] = v
        elif s.kind == "card":
            if not isinstance(v, PressureCard):
                raise ParameterError(f"parameter {k!r} must be a pressure card, got {v!r}",
                                     "give the card with --pressure-card FILE.csv or a [pressure_card] table")
            out[k] = v
        elif s.kind == "choice":
            if v not in s.choices:
                raise ParameterError(f"parameter {k!r} = {v!r} is not one of {', '.join(s.choices)}",
                                     f"set {k} to one of: {', '.join(s.choices)}")
            out[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ParameterError(f"parameter {k!r} must be a number [{s.unit}], got {v!r}",
                                     f"write {k} as a number in {s.unit}")
            v = float(v)
            if not math.isfinite(v):
                raise ParameterError(f"parameter {k!r} must be finite, got {v}", f"give {k} a finite value")
            if s.positive and v <= 0:
                raise ParameterError(f"parameter {k!r} must be > 0 [{s.unit}], got {v:g}",
                                     f"give {k} a positive value")
            if s.nonnegative and v < 0:
                raise ParameterError(f"parameter {k!r} must be >= 0 [{s.unit}], got {v:g}",
                                     f"give {k} a non-negative value")
            out[k] = v
    return out


def check_consistency(p: dict) -> None:
    """Cross-parameter checks: locked mechanism, pressures, exponent, rod fits the bore.

    Raises
    ------
    ParameterError
        On the first failed check.
    """
    missing = [k for k, s in SPECS.items() if k not in p and not s.optional]
    if missing:
        raise ParameterError(f"parameter set lacks {', '.join(missing)}",
                             "add them to the TOML file or start from a built-in set with base = \"default\"")
    r, l, d = p["crank_radius"], p["conrod_length"], p["subsidence"]
    if r >= l:
        raise ParameterError(
            f"locked mechanism: crank_radius = {r:g} m >= conrod_length = {l:g} m; the crank cannot turn",
            "make conrod_length longer than crank_radius (typically 3-6 times)")
    if abs(d) >= l - r:
        raise ParameterError(
            f"locked mechanism: |subsidence| = {abs(d):g} m >= conrod_length - crank_radius = {l - r:g} m; "
            "the conrod cannot reach the crosshead at the crank-end dead centre",
            "subsidence is a small offset (micrometres to millimetres); check its unit is metres")
    if p["discharge_pressure"] <= p["suction_pressure"]:
        raise ParameterError(
            f"discharge_pressure = {p['discharge_pressure']:g} Pa must exceed suction_pressure = "
            f"{p['suction_pressure']:g} Pa", "pressures are absolute, in Pa (1 bar = 1e5 Pa)")
    if p["polytropic_exponent"] <= 1.0:
        raise ParameterError(
            f"polytropic_exponent = {p['polytropic_exponent']:g} must be > 1",
            "use a value between 1 (isothermal) and the gas's isentropic exponent (1.4 for air)")
    if not 0.0 < p["restitution"] <= 1.0:
        raise ParameterError(f"restitution = {p['restitution']:g} must be in (0, 1]",
                             "use 1 for a perfectly elastic impact, about 0.3-0.8 for a lubricated guide")
    if p["contact_exponent"] < 1.0:
        raise ParameterError(f"contact_exponent = {p['contact_exponent']:g} must be >= 1",
                             "use 1 (linear) or 1.5 (Hertz-type)")
    if p["rod_damping_ratio"] >= 1.0:
        raise ParameterError(f"rod_damping_ratio = {p['rod_damping_ratio']:g} must be < 1",
                             "typical values are 0.01-0.05")
    card = p.get("pressure_card")
    if card is not None and card.double_acting != bool(p["double_acting"]):
        if p["double_acting"]:
            raise ParameterError(f"the parameter set is double-acting but the {card} has no p_crank column",
                                 "add the crank-end pressure as a 'p_crank [Pa]' column, or set double_acting = false")
        raise ParameterError(f"the {card} has a p_crank column but the parameter set is single-acting",
                             "set double_acting = true, or remove the p_crank column from the card")
    alarm, danger = p.get("subsidence_alarm"), p.get("subsidence_danger")
    if alarm is not None and danger is not None and not alarm < danger:
        raise ParameterError(f"subsidence_alarm = {alarm:g} m must be below subsidence_danger = {danger:g} m",
                             "the alarm level warns before the danger level: make it the smaller one")
    if p["rod_diameter"] >= p["bore"]:
        raise ParameterError(f"rod_diameter = {p['rod_diameter']:g} m must be smaller than bore = {p['bore']:g} m",
                             "check the units (metres) of rod_diameter and bore")
