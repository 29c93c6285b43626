"""Fits of records with a varying speed and with measured pressure columns (issue 10; slow).

* Speed varying by ±2 % (``xh-synth --speed-variation 0.02``, period 6 revolutions: revolutions
  at 486.6, 491.2, 500.7, 505.5, 501.0, 491.6 rpm about the 496 rpm of the set), 5 % noise: fitted
  with ``--keyphasor`` (window from pulse 2, 503.1 rpm mean) the model turns as the keyphasor
  measured and d is within 2 % of the truth (measured +0.04 %, χ² 0.90); with the keyphasor
  ignored (the set's constant speed and a fitted phase) the bias is larger.
* Gas force from the shipped card with valve losses and pulsation, its pressure written per
  sample: fitted with ``--pressure`` d is within 3 % of the truth (measured +0.03 %, χ² 1.004);
  with the ideal polytropic cycle (the columns ignored) the bias is larger (+14.5 %, χ² 3.56).
  The speed test measured −8.5 % (χ² 143.8) with the keyphasor ignored. Both tests took 24 min
  on 2 shared cores.

The truths are the ``xh-synth`` inputs; the figures measured are printed (``pytest -m slow -s``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from xh_dae.cli.fit import main as fit_main
from xh_dae.cli.synth import main as synth_main

pytestmark = pytest.mark.slow
CARD = Path(__file__).resolve().parents[1] / "data" / "samples" / "pressure_card_valve_losses.csv"


def _fit(path: Path, out: Path, *extra) -> dict:
    code = fit_main([str(path), "--spread", "0", "--no-plots", "--out", str(out), "-q", *extra])
    summary = json.loads((out / "fit.json").read_text())
    assert code == summary["exit_code"]
    return summary


def _bias(summary: dict, truth: dict) -> float:
    return summary["estimates"]["subsidence"]["value"] / truth["parameters"]["subsidence"] - 1


def test_speed_variation_bias_with_and_without_the_keyphasor(tmp_path):
    rec = tmp_path / "sv.csv"
    assert synth_main(["--speed-variation", "0.02", "--keyphasor", "--no-crank-angle", "--cycles", "7",
                       "--seed", "3", "--out", str(rec), "-q"]) == 0
    truth = json.loads((tmp_path / "sv.truth.json").read_text())
    with_kp = _fit(rec, tmp_path / "kp", "--keyphasor", "keyphasor [V]")
    without = _fit(rec, tmp_path / "nokp")
    b_kp, b_no = _bias(with_kp, truth), _bias(without, truth)
    speeds = [r["speed_rpm"] for r in with_kp["dataset"]["keyphasor"]["revolutions"]]
    print(f"\nspeed per revolution {[round(s, 2) for s in speeds]} rpm; d bias with the keyphasor "
          f"{100 * b_kp:+.2f} % (chi2 {with_kp['chi2_reduced']:.3f}, exit {with_kp['exit_code']}), "
          f"without {100 * b_no:+.2f} % (chi2 {without['chi2_reduced']:.3f}, exit {without['exit_code']})")
    assert max(speeds) / min(speeds) > 1.03  # the record does vary by +-2 %
    assert abs(b_kp) < 0.02
    assert abs(b_no) > abs(b_kp) and without["chi2_reduced"] > 3 * with_kp["chi2_reduced"]


def test_pressure_columns_remove_the_ideal_cycle_bias(tmp_path):
    rec = tmp_path / "pc.csv"
    assert synth_main(["--pressure-card", str(CARD), "--write-pressure", "--cycles", "3", "--seed", "5",
                       "--set", "subsidence=2.4e-4", "--out", str(rec), "-q"]) == 0
    truth = json.loads((tmp_path / "pc.truth.json").read_text())
    measured = _fit(rec, tmp_path / "p", "--pressure", "p_head [Pa]")
    ideal = _fit(rec, tmp_path / "ideal")
    b_p, b_i = _bias(measured, truth), _bias(ideal, truth)
    print(f"\nd bias with the pressure columns {100 * b_p:+.2f} % (chi2 {measured['chi2_reduced']:.3f}), "
          f"ideal cycle {100 * b_i:+.2f} % (chi2 {ideal['chi2_reduced']:.3f})")
    assert measured["parameters"]["pressure_card"]["points"] > 1000  # the window's card drove the model
    assert abs(b_p) < 0.03
    assert abs(b_i) > 2 * abs(b_p)
