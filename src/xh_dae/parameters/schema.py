"""The parameters xh-dae knows: name, unit, meaning and the checks each value must pass.

The name is at once the TOML key, the ``--set KEY=VALUE`` key, and the key in the resolved
``summary.json``; the unit is the SI unit the value is given in (``speed_rpm`` is the one
exception the key itself announces).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

from ..errors import ParameterError


@dataclass(frozen=True)
class ParameterSpec:
    """Definition of one parameter.

    Attributes
    ----------
    name
        Key in TOML files, ``--set`` and outputs.
    unit
        SI unit (``"-"`` for dimensionless, ``""`` for text/boolean switches).
    description
        One line for ``--help``, the README and reports.
    kind
        ``"float"`` (a number the models take as an input), ``"level"`` (a number the models never
        see: a monitoring level read by the reports, so that adding one changes no compiled model),
        ``"bool"``, ``"choice"`` or ``"card"`` (a
        :class:`~xh_dae.physics.pressure_card.PressureCard`).
    positive
        Value must be > 0 (floats).
    nonnegative
        Value must be >= 0 (floats).
    choices
        Allowed values for ``kind == "choice"``.
    optional
        May be absent (``None``) in a resolved set; a default rule fills it in (see
        :func:`xh_dae.parameters.set.resolve_defaults`).
    """

    name: str
    unit: str
    description: str
    kind: str = "float"
    positive: bool = False
    nonnegative: bool = False
    choices: tuple[str, ...] = field(default_factory=tuple)
    optional: bool = False

    @property
    def label(self) -> str:
        """``"name [unit]"`` — the column/axis label form."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name


_P = ParameterSpec

SPECS: dict[str, ParameterSpec] = {s.name: s for s in [
    # --- geometry and speed ------------------------------------------------------------
    _P("crank_radius", "m", "crank radius r (half the stroke)", positive=True),
    _P("conrod_length", "m", "connecting-rod length l (crank pin to crosshead pin)", positive=True),
    _P("speed_rpm", "rpm", "crank speed (theta = omega t, omega = 2 pi speed_rpm / 60)", positive=True),
    _P("subsidence", "m", "subsidence d of the crosshead below the guide line (>= 0 sunk)"),
    _P("reciprocating_mass", "kg", "horizontal reciprocating mass m3 (crosshead + piston rod + piston)",
       positive=True),
    # --- gas cycle ---------------------------------------------------------------------
    _P("bore", "m", "cylinder bore (piston diameter)", positive=True),
    _P("clearance_length", "m", "head-end clearance length S0 (clearance volume / piston area)",
       positive=True),
    _P("suction_pressure", "Pa", "suction pressure p_in (absolute)", positive=True),
    _P("discharge_pressure", "Pa", "discharge pressure p_out (absolute)", positive=True),
    _P("polytropic_exponent", "-", "polytropic exponent m of expansion and compression", positive=True),
    _P("back_pressure", "Pa", "pressure on the crank side of a single-acting piston (distance piece)",
       nonnegative=True),
    _P("double_acting", "", "true: a crank-end chamber works too (phases shifted by pi)", kind="bool"),
    _P("crank_end_clearance_length", "m",
       "crank-end clearance length (crank-end clearance volume / annulus area); used if double_acting",
       positive=True, optional=True),
    _P("pressure_card", "",
       "measured cylinder pressure over one revolution (xh-sim --pressure-card); replaces the polytropic "
       "cycle", kind="card", optional=True),
    # --- piston rod ----------------------------------------------------------------------
    _P("rod_youngs_modulus", "Pa", "Young's modulus E of the piston rod", positive=True),
    _P("rod_diameter", "m", "piston-rod diameter (I = pi D^4 / 64)", positive=True),
    _P("rod_length_tdc", "m", "free rod length L0 at the head-end dead centre (Eq 10: L = L0 + u)",
       positive=True),
    _P("rod_length_model", "",
       "'tdc': L0 = rod_length_tdc; 'paper': L0 = clearance_length, the paper's literal Eq 10",
       kind="choice", choices=("tdc", "paper")),
    # --- dynamic model (DAE): crosshead, rod dynamics, guide contact -------------------
    _P("crosshead_mass", "kg",
       "vertical inertia of the crosshead (default: equal to reciprocating_mass, as in the paper)",
       positive=True, optional=True),
    _P("rod_density", "kg/m^3", "density of the piston rod (Rayleigh–Ritz rod mass)", nonnegative=True),
    _P("rod_damping_ratio", "-", "damping ratio of the rod's first tip-held mode (stiffness-proportional)",
       nonnegative=True),
    _P("guide_clearance", "m", "clearance c between the lower and the upper guide", positive=True),
    _P("contact_law", "", "'flores' (any restitution) or 'lankarani-nikravesh' (restitution near 1)",
       kind="choice", choices=("flores", "lankarani-nikravesh")),
    _P("contact_stiffness", "N/m^n", "guide contact stiffness K in F = K delta^n (1 + chi delta_dot / v-)",
       positive=True),
    _P("contact_exponent", "-", "guide contact exponent n (1 linear, 1.5 Hertz-type)", positive=True),
    _P("restitution", "-", "coefficient of restitution e of a crosshead-guide impact", positive=True),
    _P("contact_min_speed", "m/s", "floor of the impact speed v- used in the contact damping term",
       positive=True),
    _P("guide_friction", "-", "Coulomb friction coefficient of the shoe on the guide (smoothed)",
       nonnegative=True),
    _P("gravity", "m/s^2", "gravitational acceleration acting downward (-y); 0 as in the paper",
       nonnegative=True),
    # --- monitoring levels (xh-report trend; not inputs of any model) -----------------------
    _P("subsidence_alarm", "m", "alarm level of the subsidence d (xh-report trend --alarm)", kind="level",
       positive=True, optional=True),
    _P("subsidence_danger", "m", "danger level of the subsidence d (xh-report trend --danger; exit 1 when "
       "the latest estimate reaches it)", kind="level", positive=True, optional=True),
]}


def spec(name: str) -> ParameterSpec:
    """The :class:`ParameterSpec` of ``name``; unknown names raise with close matches listed."""
    try:
        return SPECS[name]
    except KeyError:
        raise ParameterError(f"unknown parameter {name!r}", _suggest(name)) from None


def _suggest(name: str) -> str:
    close = difflib.get_close_matches(name, SPECS, n=3, cutoff=0.5)
    if close:
        return "did you mean " + " or ".join(repr(c) for c in close) + "?"
    return "valid parameters: " + ", ".join(SPECS)
