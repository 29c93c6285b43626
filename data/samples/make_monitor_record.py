"""Make the synthetic monitoring record ``monitor_keyphasor.csv`` (and its ``.truth.json``).

What a reciprocating-compressor monitoring system records, simulated (no measurement):

* the contact-guide DAE of the default machine at d = 0.24 mm, m3 = 72 kg, E = 1.85e11 Pa,
  driven at a crank speed swinging ±2 % about 496 rpm with a period of 6 revolutions
  (``xh-synth --speed-variation 0.02``: the DAE itself turns at the varying speed);
* the head-end cylinder pressure of the shipped card ``pressure_card_valve_losses.csv`` (valve
  losses and pulsation) as the gas force, written per sample in bar (absolute, noise-free);
* a once-per-revolution keyphasor pulse (0/5 V, rising edge at the head-end dead centre, 0°);
* the crosshead accelerometer, vertical and horizontal, in g, with 5 % white noise; no crank-angle
  column (the keyphasor gives it).

It is ``xh-synth --set subsidence=2.4e-4 --set reciprocating_mass=72 --set rod_youngs_modulus=1.85e11
--pressure-card data/samples/pressure_card_valve_losses.csv --write-pressure --speed-variation 0.02
--keyphasor --no-crank-angle --noise 0.05 --seed 2027 --rate 10000 --cycles 6`` with the
accelerations divided by g (9.80665 m/s²) and the pressure by 1e5 Pa/bar, the columns renamed
accordingly. Fit it with::

    xh-fit data/samples/monitor_keyphasor.csv --keyphasor "keyphasor [V]" --pressure "p_head [bar]"

Run from the repository root::

    python data/samples/make_monitor_record.py     # writes the CSV and the truth beside this file
"""

from __future__ import annotations

import json
from pathlib import Path

from xh_dae import columns as C
from xh_dae import load_parameter_set
from xh_dae.estimation.dataset import G0
from xh_dae.estimation.synth import synthesize
from xh_dae.io import to_json, write_csv, write_json
from xh_dae.physics.pressure_card import UNITS, PressureCard

HERE = Path(__file__).resolve().parent
CSV = HERE / "monitor_keyphasor.csv"
TRUTH = HERE / "monitor_keyphasor.truth.json"


def main() -> None:
    card = PressureCard.from_csv(HERE / "pressure_card_valve_losses.csv")
    params = load_parameter_set("default", {"subsidence": 2.4e-4, "reciprocating_mass": 72.0,
                                            "rod_youngs_modulus": 1.85e11}).updated(pressure_card=card)
    table, truth = synthesize(params, noise=0.05, seed=2027, rate=10_000.0, cycles=6, crank_angle=False,
                              write_pressure=True, speed_variation=0.02, keyphasor=True, keyphasor_angle=0.0)
    out = table.rename(columns={C.A_Y3: "a_y3 [g]", C.A3: "a3 [g]", C.P_HEAD: "p_head [bar]"})
    out["a_y3 [g]"] /= G0
    out["a3 [g]"] /= G0
    out["p_head [bar]"] /= UNITS["bar"]
    truth.update({"csv": CSV.name, "synthetic": True, "units": {"a_y3 [g]": "g = 9.80665 m/s^2",
                                                                "a3 [g]": "g", "p_head [bar]": "bar, absolute"},
                  "command": "python data/samples/make_monitor_record.py", "keyphasor_angle_deg": 0.0,
                  "pressure_card_file": "pressure_card_valve_losses.csv"})
    # the card's source relative to this folder (the truth names no machine's paths)
    truth = json.loads(to_json(truth).replace(str(HERE) + "/", ""))
    write_csv(CSV, out)
    write_json(TRUTH, truth)
    print(f"wrote {CSV} ({len(out)} samples, {truth['cycles']} revolutions) and {TRUTH}; "
          f"speed per revolution {[round(float(v), 2) for v in truth['keyphasor']['speed_per_revolution_rpm']]} rpm, "
          f"d = {truth['parameters']['subsidence']:.6g} m")


if __name__ == "__main__":
    main()
