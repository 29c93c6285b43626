"""The values of a sensitivity sweep: ranges, default ranges, their validation, the FD scale.

A sweep varies one numeric parameter k over increasing values (and, for a 2-D map, a second one).
Every value must give a valid parameter set (:func:`validate_values`); without given values the
range is :func:`default_range`. Parameters that follow a swept one by default are pinned at their
nominal values (:func:`pin_ties`), so that dθ/dk is a partial derivative.

Errors name the caller's arguments as the caller knows them: :class:`ArgumentNames` holds those
names — the Python keywords by default (:data:`PYTHON_NAMES`); the command line passes its own
(``--range``, ``--param2``, ...; :data:`xh_dae.cli.sensitivity_options.CLI_NAMES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError, UsageError
from ...parameters import SPECS, spec
from ...parameters.set import TIED_DEFAULTS

#: default number of sweep points (1-D) and of points of the second parameter (2-D)
DEFAULT_N, DEFAULT_N2 = 101, 41
#: half-widths tried for a default range around the nominal value (first valid one wins)
DEFAULT_FRACTIONS = (0.5, 0.2, 0.1, 0.05)
#: the default subsidence sweep is 0 to this [m] (the paper report's Fig 8(b) sweep)
DEFAULT_SUBSIDENCE_MAX = 5e-4


@dataclass(frozen=True)
class ArgumentNames:
    """How the caller names the sweep's inputs, for error messages and hints.

    Attributes
    ----------
    param, values, param2, values2, branch, model
        The names of the swept parameter, its values, the 2-D map's parameter and values, the
        map's branch and the model.
    values_form
        How a range is written after the ``values`` name in a hint (``" LO:HI:N"`` on the
        command line, ``"=[LO, ..., HI]"`` in Python).
    cli
        Command-line style: options as ``--rod-modes`` and values after a space (``--range 0:1:3``);
        else keywords as ``rod_modes`` and values after ``=`` (``rod_modes=13``).
    """

    param: str = "param"
    values: str = "values"
    param2: str = "param2"
    values2: str = "values2"
    branch: str = "branch"
    model: str = "model"
    values_form: str = "=[LO, ..., HI]"
    cli: bool = False

    def option(self, key: str) -> str:
        """The name of the model option ``key`` (a keyword of the point function)."""
        return "--" + key.replace("_", "-") if self.cli else key

    def given(self, name: str, value) -> str:
        """``name`` with a value as the caller wrote it: ``--cycles 1`` or ``cycles=1``."""
        return f"{name} {value}" if self.cli else f"{name}={value!r}"


#: the Python keywords of :func:`~xh_dae.analysis.sensitivity.sweep.compute_sensitivity`
PYTHON_NAMES = ArgumentNames()


@dataclass(frozen=True)
class SweepRange:
    """``n`` evenly spaced values from ``lo`` to ``hi`` (inclusive) [SI unit of the parameter]."""

    lo: float
    hi: float
    n: int

    @property
    def values(self) -> np.ndarray:
        """The sweep values."""
        return np.linspace(self.lo, self.hi, self.n)

    @property
    def text(self) -> str:
        """``"LO:HI:N"`` (the form of ``xh-report sensitivity --range``)."""
        return f"{self.lo:.17g}:{self.hi:.17g}:{self.n}"


def sweepable_parameters() -> list[str]:
    """Names of the numeric parameters (those a sweep may vary)."""
    return [n for n, s in SPECS.items() if s.kind == "float"]


def check_param(name: str, label: str = "param", names: ArgumentNames = PYTHON_NAMES):
    """The :class:`~xh_dae.parameters.ParameterSpec` of a sweepable parameter.

    Parameters
    ----------
    name
        The parameter.
    label
        The caller's name for the argument (``names.param`` or ``names.param2``).

    Raises
    ------
    ParameterError
        Unknown name (with close matches).
    UsageError
        A switch or a choice, which cannot be swept.
    """
    s = spec(name)
    if s.kind != "float":
        raise UsageError(f"{names.given(label, name)}: {name!r} is a {s.kind} switch, not a number, and cannot be "
                         "swept", "sweep one of: " + ", ".join(sweepable_parameters()))
    return s


def pin_ties(params, names) -> tuple[object, list[str]]:
    """Fix optional parameters that follow a swept one by default at their nominal values.

    ``crank_end_clearance_length`` follows ``clearance_length`` and ``crosshead_mass`` follows
    ``reciprocating_mass`` unless given. A sweep of the leader moves only the leader (the
    derivative dθ/dk is a partial derivative), so the follower is set explicitly.

    Returns
    -------
    (ParameterSet, notes)
        The set with the followers pinned, and one sentence per pinned parameter.
    """
    given = params.given()
    pins = {dep: params[dep] for dep, src in TIED_DEFAULTS.items()
            if src in names and given.get(dep) is None and dep not in names}
    notes = [f"{dep} is held at its nominal value {v:g} {SPECS[dep].unit} while {TIED_DEFAULTS[dep]} is swept "
             f"(by default it follows {TIED_DEFAULTS[dep]}; set it with --set to change it)"
             for dep, v in pins.items()]
    return (params.updated(pins) if pins else params), notes


def format_value(v: float, unit: str) -> str:
    """``v`` to 6 digits with its unit (none for dimensionless parameters)."""
    return f"{v:.6g} {unit}".strip() if unit not in ("", "-") else f"{v:.6g}"


def validate_values(params, param: str, values, label: str | None = None, param2: str | None = None,
                    values2=None, names: ArgumentNames = PYTHON_NAMES) -> None:
    """Check that every sweep value (every pair, for a 2-D map) gives a valid parameter set.

    Parameters
    ----------
    label
        The caller's name for the values checked (default ``names.values``), named in the error.

    Raises
    ------
    ParameterError
        Naming how many values fail, the first one and why, and the valid part of the range.
    """
    label = names.values if label is None else label
    vals = np.asarray(values, dtype=float)
    grid = [(float(v), None) for v in vals] if param2 is None else \
        [(float(v), float(w)) for w in np.asarray(values2, dtype=float) for v in vals]
    bad, first = [], None
    for v, w in grid:
        upd = {param: v} if w is None else {param: v, param2: w}
        try:
            params.updated(upd)
        except ParameterError as e:
            bad.append((v, w))
            if first is None:
                first = (v, w, e.message)
    if not bad:
        return
    v, w, msg = first
    u = spec(param).unit
    where = f"{param} = {format_value(v, u)}" + (
        "" if w is None else f", {param2} = {format_value(w, spec(param2).unit)}")
    ok = [x for x in vals if all(x != b[0] for b in bad)] if param2 is None else []
    hint = (f"valid values of this sweep lie in [{format_value(min(ok), '')}, {format_value(max(ok), u)}]; "
            f"narrow {label}" if ok
            else f"choose {label}{names.values_form} inside the valid range of {param}")
    raise ParameterError(f"{label}: {len(bad)} of {len(grid)} sweep values give an invalid parameter set; "
                         f"the first, {where}: {msg}", hint)


def default_range(params, param: str, n: int = DEFAULT_N, names: ArgumentNames = PYTHON_NAMES,
                  label: str | None = None) -> tuple[SweepRange, str]:
    """The sweep used when no values are given, and a sentence saying what it is.

    Subsidence: 0 to 0.5 mm (the paper report's Fig 8(b) sweep). Any other parameter:
    ±50 % of its nominal value, or ±20 %, ±10 %, ±5 % if the wider range leaves the valid
    parameter space (locked mechanism, discharge ≤ suction, m ≤ 1, ...).

    Parameters
    ----------
    label
        The caller's name for these values (default ``names.values``), named in the hint.

    Raises
    ------
    UsageError
        If the nominal value is 0 (no relative range), or no candidate range is valid.
    """
    label = names.values if label is None else label
    if param == "subsidence":
        return (SweepRange(0.0, DEFAULT_SUBSIDENCE_MAX, n),
                f"0 to {DEFAULT_SUBSIDENCE_MAX * 1e3:g} mm (default)")
    nominal = float(params[param])
    u = spec(param).unit
    if nominal == 0.0:
        raise UsageError(f"{param} is 0 in this parameter set, so there is no default ±50 % range",
                         f"give {label}{names.values_form} for {param} [{u}]")
    for frac in DEFAULT_FRACTIONS:
        r = SweepRange(*sorted((nominal * (1 - frac), nominal * (1 + frac))), n)
        try:
            validate_values(params, param, r.values)
        except ParameterError:
            continue
        return r, f"±{frac * 100:g} % of the nominal {format_value(nominal, u)} (default)"
    raise UsageError(f"no default range around {param} = {format_value(nominal, u)} gives valid parameter sets",
                     f"give {label}{names.values_form} for {param}")


def sweep_scale(values) -> float:
    """Scale S of a sweep for FD steps: max(max |k|, span), or 1 if both are 0."""
    v = np.asarray(values, dtype=float)
    s = max(float(np.max(np.abs(v))), float(np.ptp(v)) if v.size > 1 else 0.0)
    return s if s > 0 else 1.0
