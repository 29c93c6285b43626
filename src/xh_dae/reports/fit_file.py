"""A finished fit read back from its ``fit.json``: estimates, the fitted parameter set, the phase.

``fit.json`` (written by ``xh-fit``, :func:`xh_dae.estimation.batch.fit_summary`) holds the
estimates (:meth:`xh_dae.estimation.result.Estimate.to_dict`: value, stderr, ci95, unit, kind),
the derived quantities and, under ``parameters``, the parameter set the fit started from. The
fitted parameter set is that set with the estimates applied by the fit's own rules
(:mod:`xh_dae.estimation.parameters`):

* an estimate of kind ``model`` sets its parameter;
* one of kind ``derived`` sets its target through :data:`~xh_dae.estimation.parameters.DERIVED`
  (``rod_bending_stiffness`` -> ``rod_youngs_modulus`` = E·I / I);
* ``crosshead_mass`` follows ``reciprocating_mass`` when the fit says it was tied to it;
* ``nuisance`` estimates (phase, sensor gains and biases) describe the record, not the machine:
  the phase is the crank angle at the first sample of the fitted window (``dataset.window
  .t_start_s``, else the record's first sample).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import DataError, ParameterError
from ..estimation.parameters import DERIVED
from ..parameters import ParameterSet
from ..physics.pressure_card import PressureCard


@dataclass
class FitFile:
    """What a monitor or trend report needs of a ``fit.json`` (module doc).

    Attributes
    ----------
    path
        The file.
    estimates
        Name -> the estimate's dict as in the file (``value``, ``stderr``, ``ci95``, ``unit``, ``kind``).
    derived
        Derived quantities as in the file.
    params
        The fitted :class:`~xh_dae.parameters.ParameterSet`.
    phase
        Crank angle at ``t_start`` [rad], or None when the record had a crank-angle column.
    t_start
        Time of the first sample of the fitted window [s].
    simulation
        The fit's simulation settings (``rod_modes``, ``rtol``, ...).
    converged, exit_code
        The fit's verdict.
    """

    path: Path
    estimates: dict
    derived: dict
    params: object
    phase: float | None
    t_start: float
    simulation: dict = field(default_factory=dict)
    converged: bool = False
    exit_code: int | None = None


def _card(values: dict, path: Path, card):
    """The fit's pressure card: ``card`` if given, else the card file the fit read (checked by digest)."""
    info = values.get("pressure_card")
    if not isinstance(info, dict):
        return card
    if card is not None:
        return card
    src = info.get("source")
    if not src or not Path(src).is_file():
        raise DataError(f"{path}: the fit used the pressure card {src!r}, which is not found",
                        "give the card with --pressure-card FILE.csv")
    found = PressureCard.from_csv(src, info.get("units"))
    if info.get("values_sha256") and found.digest != info["values_sha256"]:
        raise DataError(f"{path}: the pressure card {src} has changed since the fit",
                        "give the card the fit used with --pressure-card FILE.csv")
    return found


def load_fit_file(path, overrides=None, card=None) -> FitFile:
    """Read ``fit.json`` and build the fitted parameter set (module doc).

    Parameters
    ----------
    path
        ``fit.json`` of ``xh-fit`` (single or batch).
    overrides
        Parameter overrides applied last (``--set``).
    card
        A :class:`~xh_dae.physics.pressure_card.PressureCard` replacing the one the fit used.

    Raises
    ------
    DataError
        Missing file, not JSON, no ``estimates``/``parameters``, or estimates that make an invalid
        parameter set (exit code 3).
    """
    path = Path(path)
    hint = "give the fit.json an xh-fit run wrote (its output folder holds it)"
    if not path.is_file():
        raise DataError(f"fit file {path} does not exist", hint)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"fit file {path} is not JSON ({e})", hint) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("estimates"), dict) \
            or not isinstance(doc.get("parameters"), dict):
        raise DataError(f"fit file {path} has no 'estimates' and 'parameters' (not an xh-fit result)", hint)
    est, derived = doc["estimates"], doc.get("derived") or {}
    try:
        values = dict(doc["parameters"])
        values["pressure_card"] = _card(values, path, card)
        set_name = (doc.get("configuration") or {}).get("parameter_set") or "custom"
        base = ParameterSet(values, name=f"{set_name} + fit estimates")
        over = {}
        for name, e in est.items():
            if e.get("kind") == "model":
                over[name] = float(e["value"])
            elif e.get("kind") == "derived" and name in DERIVED:
                over[DERIVED[name].target] = float(DERIVED[name].to_target(float(e["value"]), base))
        if "tied" in str((derived.get("crosshead_mass") or {}).get("note", "")) and "reciprocating_mass" in over:
            over["crosshead_mass"] = over["reciprocating_mass"]
        params = base.updated({**over, **dict(overrides or {})})
    except (ParameterError, KeyError, TypeError, ValueError) as e:
        raise DataError(f"fit file {path}: its parameters and estimates do not make a valid parameter set ({e})",
                        hint) from None
    ds = doc.get("dataset") or {}
    t_start = float((ds.get("window") or {}).get("t_start_s", ds.get("t_start_s", 0.0)) or 0.0)
    phase = est.get("phase", {}).get("value")
    return FitFile(path=path, estimates=est, derived=derived, params=params,
                   phase=None if phase is None else float(phase) % (2 * math.pi), t_start=t_start,
                   simulation=dict((doc.get("settings") or {}).get("simulation") or {}),
                   converged=bool(doc.get("converged")), exit_code=doc.get("exit_code"))
