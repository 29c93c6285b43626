"""The machine state a record measures, put into the fitted model's parameter set.

* **Speed** (a keyphasor, :mod:`~xh_dae.estimation.keyphasor`): ``speed_rpm`` becomes the fitted
  window's mean measured speed, 30/π · (θ_last − θ_first)/(t_last − t_first). The fit's model is
  driven by the measured angle itself (:meth:`~xh_dae.estimation.keyphasor.Keyphasor.drive`);
  the mean speed is what the parts that fold the window onto one revolution (the initialisation
  scan, the spread) and the tolerances' scales use.
* **Cylinder pressure** (``xh-fit --pressure COL``): the window's pressures become the model's
  pressure card, :meth:`~xh_dae.physics.pressure_card.PressureCard.from_samples` — the ensemble
  over the window's revolutions in crank angle, because the model's gas force is a function of the
  crank angle (periodic, like a card) and the ensemble averages the cycle-to-cycle scatter out;
  the gas force then goes through the one gas-force code path like any card
  (:func:`~xh_dae.physics.gas.cylinder_pressures`).
"""

from __future__ import annotations

import logging
import math

from .. import columns as C
from ..errors import DataError
from ..physics.pressure_card import PressureCard
from .dataset import Dataset
from .keyphasor import mean_speed

log = logging.getLogger(__name__)


def measured_parameters(window: Dataset, params):
    """``params`` with the speed and pressure card ``window`` measures (module doc), else unchanged.

    Raises
    ------
    DataError
        Pressure columns without crank angles (no keyphasor and no crank-angle column), or
        pressure columns that do not match the parameter set's single/double action.
    """
    out = params
    if window.keyphasor is not None:
        rpm = mean_speed(window.time, window.crank_angle) * 30 / math.pi
        log.info("model speed %.6g rpm: the mean of the window's keyphasor revolutions (parameter set: %.6g rpm)",
                 rpm, params["speed_rpm"])
        out = out.updated(speed_rpm=rpm)
    if window.pressures:
        if window.crank_angle is None:
            raise DataError(f"{window.source}: the pressure columns need the crank angle of every sample",
                            "give the keyphasor (--keyphasor COL) or a 'crank angle [deg]' column")
        double = bool(params["double_acting"])
        if double and C.P_CRANK not in window.pressures:
            raise DataError(f"{window.source}: the parameter set {params.name!r} is double-acting and needs the "
                            "crank-end pressure too", "give --pressure-crank-end COL, or --set double_acting=false")
        if not double and C.P_CRANK in window.pressures:
            raise DataError(f"{window.source}: --pressure-crank-end given, but the parameter set {params.name!r} "
                            "is single-acting", "leave out --pressure-crank-end, or --set double_acting=true")
        card = PressureCard.from_samples(window.crank_angle, window.pressures[C.P_HEAD],
                                         window.pressures.get(C.P_CRANK),
                                         label=f"{window.source}: the pressure columns")
        log.info("gas force from the window's measured pressures: %s", card)
        out = out.updated(pressure_card=card)
    return out
