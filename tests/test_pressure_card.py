"""Measured cylinder pressure (``--pressure-card``): one gas-force code path for both models.

Where the reference values come from:

* consistency: the built-in ideal cycle (``physics/gas.py``) evaluated every 0.1° and written out
  as a card file (3600 rows, one revolution) must reproduce the built-in model's quasi-static
  jump angles to 1e-3° and the DAE's lift-off angles to 1e-2° — the reference is the model
  without a card, the card only interpolates it. Measured (quasi-static): default 0 (its four
  jumps fall in the constant-pressure suction/discharge phases), hydrogen 4.7e-6°; DAE contact,
  N = 0, 3 revolutions: default 2.7e-4°.
* the double-acting hydrogen DAE in contact mode differs from its card by up to 1.4e-2° at its
  default 0.4 mm guide clearance, and that is physics, not interpolation: the ideal cycle uses the
  crosshead's actual x3, which moves by tan φ · Δy3 (≈ 26 µm) when the crosshead crosses the
  clearance, while a card is a function of the crank angle only. So it is checked with y3 held
  (bilateral guide: 3.8e-6°) and with a 0.1 mm clearance (1.0e-3°).
* NumPy and CasADi evaluations of the same card against each other and against ``np.interp``
  with ``period`` written out here; the AD derivative against the slope of the segment.
* bad cards: each class of error gives exit code 3 and names the data row and the file line.
"""

import json
import math

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from xh_dae import QuasiStaticModel, load_parameter_set
from xh_dae.cli.sim import main as sim_main
from xh_dae.cli.synth import main as synth_main
from xh_dae.errors import DataError
from xh_dae.parameters import to_toml
from xh_dae.physics.forces import guide_normal_force
from xh_dae.physics.gas import cylinder_pressures
from xh_dae.physics.kinematics import crosshead_position
from xh_dae.physics.pressure_card import PressureCard, write_card


def ideal_card_file(path, params, units="Pa"):
    """The built-in cycle of ``params`` every 0.1 deg as a card file; returns the path."""
    deg = np.arange(3600) * 0.1
    th = np.radians(deg)
    phe, pce = cylinder_pressures(th, crosshead_position(th, params), params)
    write_card(path, deg, phe, pce if params["double_acting"] else None, units=units)
    return path


@pytest.fixture(scope="module")
def cards(tmp_path_factory):
    d = tmp_path_factory.mktemp("cards")
    return {name: PressureCard.from_csv(ideal_card_file(d / f"{name}.csv", load_parameter_set(name)))
            for name in ("default", "hydrogen")}


def test_numpy_and_casadi_agree_with_periodic_interpolation():
    rng = np.random.default_rng(3)
    deg = np.sort(rng.choice(np.arange(0, 3600) * 0.1, 200, replace=False))
    p = 1e5 + 2e5 * rng.random(deg.size)
    card = PressureCard.from_arrays(deg, p, units="Pa")
    th = rng.uniform(-4 * math.pi, 6 * math.pi, 500)
    ref = np.interp(np.degrees(th), deg, p, period=360.0)
    np.testing.assert_allclose(card.pressures(th)[0], ref, rtol=1e-12)
    x = ca.SX.sym("x")
    pe = card.pressures(x)[0]
    f = ca.Function("f", [x], [pe, ca.jacobian(pe, x)]).map(th.size)
    val, slope = (np.asarray(o).ravel() for o in f(th[None, :]))
    np.testing.assert_allclose(val, ref, rtol=1e-12)
    # the derivative is the slope of the segment the angle falls in
    w = np.mod(np.degrees(th), 360.0)
    ext_d = np.concatenate([[deg[-1] - 360], deg, [deg[0] + 360]])
    ext_p = np.concatenate([[p[-1]], p, [p[0]]])
    i = np.searchsorted(ext_d, w, side="right") - 1
    want = np.degrees(1.0) * (ext_p[i + 1] - ext_p[i]) / (ext_d[i + 1] - ext_d[i])
    np.testing.assert_allclose(slope, want, rtol=1e-9)
    same = PressureCard.from_arrays(list(deg), list(p))
    assert card == same and hash(card) == hash(same) and card != PressureCard.from_arrays(deg, p * 1.001)


@pytest.mark.parametrize("name", ["default", "hydrogen"])
def test_ideal_cycle_card_reproduces_the_jump_angles(cards, name):
    ps = load_parameter_set(name)
    card = cards[name]
    assert card.double_acting == ps["double_acting"]
    pc = ps.updated(pressure_card=card)
    th = np.linspace(0, 2 * math.pi, 7201)
    # the card is used and interpolates the cycle closely (worst at the valve-opening kinks: 4e-4)
    f_card, f_ideal = QuasiStaticModel(pc).evaluate(th), QuasiStaticModel(ps).evaluate(th)
    np.testing.assert_allclose(f_card.F_h, f_ideal.F_h, atol=1e-3 * np.abs(f_ideal.F_h).max())
    a, b = QuasiStaticModel(ps).jump_angles(), QuasiStaticModel(pc).jump_angles()
    assert a.counts[0] == b.counts[0] == 4
    diff = np.max(np.abs(a.angles_deg() - b.angles_deg()))
    print(f"{name}: max jump-angle difference {diff:.2e} deg")
    assert diff < 1e-3
    assert np.all(np.abs(b.F_n) < 1e-6)
    assert np.all(np.isfinite(b.sensitivity()))  # AD through the piecewise-linear card
    ra, rb = QuasiStaticModel(ps).rod_load_reversal(), QuasiStaticModel(pc).rod_load_reversal()
    np.testing.assert_allclose(rb.reversal_angles_deg, ra.reversal_angles_deg, atol=1e-3)


def _liftoffs(params, guide="contact"):
    from xh_dae.models.dynamic import DynamicModel

    s = DynamicModel(params, guide, 0).simulate(3, 3600).summary()
    return np.array(s["liftoff_angles_deg" if guide == "contact" else "jump_angles_deg"])


@pytest.mark.parametrize("name, guide, overrides", [
    ("default", "contact", {}),
    ("hydrogen", "bilateral", {}),
    ("hydrogen", "contact", {"guide_clearance": 1e-4}),
])
def test_ideal_cycle_card_reproduces_the_dae_liftoff_angles(cards, name, guide, overrides):
    ps = load_parameter_set(name, overrides)
    a = _liftoffs(ps, guide)
    b = _liftoffs(ps.updated(pressure_card=cards[name]), guide)
    assert a.size == b.size == 4
    diff = np.max(np.abs(a - b))
    print(f"{name} {guide} {overrides}: max lift-off difference {diff:.2e} deg")
    assert diff < 1e-2


def test_cli_records_the_card_and_reproduces_the_run(tmp_path, capsys):
    card = ideal_card_file(tmp_path / "card_bar.csv", load_parameter_set("default"), units="bar")
    out = tmp_path / "run"
    assert sim_main(["--model", "quasi-static", "--pressure-card", str(card), "--out", str(out), "--json",
                     "--no-plots", "--points-per-rev", "720"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["pressure_card"]["units"] == "bar" and s["pressure_card"]["points"] == 3600
    assert s["pressure_card"]["file_sha256"] == s["parameters"]["pressure_card"]["file_sha256"]
    assert (out / "pressure_card.csv").read_bytes() == card.read_bytes()
    toml = (out / "params.toml").read_text()
    assert "[pressure_card]" in toml and 'path = "pressure_card.csv"' in toml and s["pressure_card"]["file_sha256"] in toml
    df = pd.read_csv(out / "timeseries.csv")
    np.testing.assert_allclose(df["p [Pa]"], PressureCard.from_csv(card).pressures(np.radians(df["crank angle [deg]"]))[0])
    # the results folder reproduces the run by itself
    assert sim_main(["--model", "quasi-static", "--params", str(out / "params.toml"), "--out", str(tmp_path / "again"),
                     "--json", "--no-plots", "--points-per-rev", "720"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["jump_angles_deg"] == s["jump_angles_deg"]
    # a changed card is refused
    (out / "pressure_card.csv").write_text(card.read_text().replace("0.1,", "0.1000001,", 1))
    assert sim_main(["--model", "quasi-static", "--params", str(out / "params.toml"), "--out",
                     str(tmp_path / "third"), "--no-plots"]) == 3
    assert "has changed" in capsys.readouterr().err


def test_in_memory_card_round_trips_through_toml(tmp_path):
    ps = load_parameter_set("default")
    card = PressureCard.from_arrays([0, 90, 180, 270], [3e5, 1e5, 1e5, 2e5])
    path = tmp_path / "p.toml"
    path.write_text(to_toml(ps.updated(pressure_card=card)))
    back = load_parameter_set(path)
    assert back["pressure_card"] == card
    np.testing.assert_allclose(guide_normal_force(np.linspace(0, 6, 50), back),
                               guide_normal_force(np.linspace(0, 6, 50), ps.updated(pressure_card=card)))


GOOD = ["crank angle [deg],p_head [Pa]"] + [f"{a},{1e5 + a}" for a in range(0, 360, 10)]


@pytest.mark.parametrize("lines, words", [
    (GOOD[:5] + ["40,nan"] + GOOD[6:], ["not a finite number", "data row 5 (line 6)"]),
    (GOOD[:5] + ["40,"] + GOOD[6:], ["not a finite number", "data row 5 (line 6)"]),
    (GOOD[:5] + ["40,1e5x"] + GOOD[6:], ["not a number", "data row 5 (line 6)"]),
    (GOOD[:5] + ["40,-3"] + GOOD[6:], ["negative pressure", "data row 5 (line 6)", "absolute"]),
    (GOOD[:5] + ["30,1e5"] + GOOD[6:], ["does not increase", "data row 5 (line 6)", "sort"]),
    (["# a comment"] + GOOD[:5] + ["20,1e5"] + GOOD[6:], ["does not increase", "data row 5 (line 7)"]),
    (GOOD[:19], ["covers 0 to 170 deg only", "one full revolution"]),
    (GOOD + ["360,2e5", "370,1e5"], ["more than one revolution", "data row 37 (line 38)"]),
    (["crank angle [deg],p [Pa]"] + GOOD[1:], ["no 'p_head [Pa]' column", "found 'crank angle [deg]', 'p [Pa]'"]),
    (["theta,p_head [Pa]"] + GOOD[1:], ["no 'crank angle [deg]' column"]),
    (["crank angle [deg],p_head [MPa]"] + GOOD[1:], ["unknown unit", "bar"]),
    (GOOD[:3], ["at least 4"]),
])
def test_bad_cards_exit_3_naming_the_row(tmp_path, capsys, lines, words):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    code = sim_main(["--model", "quasi-static", "--pressure-card", str(path), "--out", str(tmp_path / "o"),
                     "--no-plots"])
    err = capsys.readouterr().err
    assert code == 3, err
    for w in words:
        assert w in err, err
    assert "hint:" in err and not (tmp_path / "o").exists()


def test_good_card_variants(tmp_path):
    # a closing row at 360 that repeats 0 is dropped; a card from -180 deg is the same card
    p = tmp_path / "c.csv"
    p.write_text("\n".join(GOOD + ["360,100000"]) + "\n")
    closed = PressureCard.from_csv(p)
    p.write_text("\n".join(GOOD) + "\n")
    assert closed == PressureCard.from_csv(p) and closed.theta.size == 36
    rows = sorted(((a + 180) % 360 - 180, v) for a, v in (map(float, r.split(",")) for r in GOOD[1:]))
    p.write_text("crank angle [deg],p_head [bar]\n" + "".join(f"{a},{v / 1e5}\n" for a, v in rows))
    np.testing.assert_allclose(PressureCard.from_csv(p).p_head, closed.p_head, rtol=1e-12)
    p.write_text("crank angle [deg],p_head [psi]\n" + "".join(f"{a},{v}\n" for a, v in rows))
    assert PressureCard.from_csv(p).p_head[0] == pytest.approx(1e5 * 6894.757293168361)
    with pytest.raises(DataError):
        PressureCard.from_arrays([0, 90, 180, 270], [1e5, np.nan, 1e5, 1e5])


def test_card_and_parameter_set_must_agree_on_double_acting(tmp_path, capsys):
    single = ideal_card_file(tmp_path / "single.csv", load_parameter_set("default"))
    assert sim_main(["--model", "quasi-static", "--params", "hydrogen", "--pressure-card", str(single),
                     "--out", str(tmp_path / "o"), "--no-plots"]) == 3
    assert "p_crank" in capsys.readouterr().err
    double = ideal_card_file(tmp_path / "double.csv", load_parameter_set("hydrogen"))
    assert sim_main(["--model", "quasi-static", "--pressure-card", str(double),
                     "--out", str(tmp_path / "o"), "--no-plots"]) == 3
    assert "single-acting" in capsys.readouterr().err


def test_synth_writes_the_model_pressure(tmp_path, cards):
    card = tmp_path / "h.csv"
    write_card(card, np.degrees(cards["hydrogen"].theta), cards["hydrogen"].p_head * 1.05,
               cards["hydrogen"].p_crank * 0.98)
    out = tmp_path / "s.csv"
    assert synth_main(["--params", "hydrogen", "--pressure-card", str(card), "--write-pressure", "--rod-modes", "0",
                       "--warmup", "1", "--cycles", "0.5", "--rate", "500", "--out", str(out), "-q"]) == 0
    df = pd.read_csv(out)
    truth = json.loads(out.with_name("s.truth.json").read_text())
    assert truth["pressure_columns"] == ["p_head [Pa]", "p_crank [Pa]"]
    assert truth["pressure_card"]["file_sha256"] and truth["parameter_set"]["pressure_card"]["points"] == 3600
    c = PressureCard.from_csv(card)
    phe, pce = c.pressures(np.radians(df["crank angle [deg]"].to_numpy()))
    np.testing.assert_allclose(df["p_head [Pa]"], phe, rtol=1e-9)
    np.testing.assert_allclose(df["p_crank [Pa]"], pce, rtol=1e-9)


def test_shipped_sample_card_is_valid():
    from xh_dae.parameters import data_dir

    card = PressureCard.from_csv(data_dir() / "samples" / "pressure_card_valve_losses.csv")
    assert card.units == "bar" and card.theta.size == 3600 and not card.double_acting
    ps = load_parameter_set("default")
    # valve losses: below suction and above discharge line pressure
    assert card.p_head.min() < 0.95 * ps["suction_pressure"] and card.p_head.max() > 1.05 * ps["discharge_pressure"]
    assert QuasiStaticModel(ps.updated(pressure_card=card)).jump_angles().counts[0] == 4
