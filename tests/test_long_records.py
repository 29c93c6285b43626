"""Long records, fitted windows, units (issue 10, items 3 and 4).

* Rounded timestamps: a uniform clock printed with 9 significant digits is recognised as one (no
  warning, the uniform clock used), a truly jittered clock still resampled with the warning.
* Time columns in ms or µs: exit 3 with the rate found, the likely unit and the fix.
* Units: ``a_y3 [g]`` read in g (1 g = 9.80665 m/s², CGPM 1901), ``--accel-units`` for every
  channel.
* Windows: ``Dataset.window`` / ``xh-fit --revolutions N --start-revolution K`` pick the samples
  with K·P <= t - t0 < (K+N)·P (P = 60/rpm), errors for windows beyond the record (exit 3).
* Bounded memory, checked by what is simulated, not by timing: a 20-s record at 20 kHz is never
  simulated whole, neither by the fit nor by the revolution-to-revolution spread.

Reference values: 496 rpm (default parameter set) is a period of 60/496 s; at 500 rpm (used where
whole samples per revolution make a record tile without a seam) 0.12 s, 2400 samples at 20 kHz and
1200 at 10 kHz. Speeds are no timing: the benchmark ``benchmarks/bench_io.py`` measures those.
"""

from __future__ import annotations

import json
import logging
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from xh_dae.cli.fit import main as fit_main
from xh_dae.errors import DataError, UsageError
from xh_dae.estimation.csv_table import numeric_column as _numeric
from xh_dae.estimation.csv_table import read_text_table as _read_text_table
from xh_dae.estimation.csv_table import uniform_clock
from xh_dae.estimation.dataset import DEFAULT_REVOLUTIONS, G0, load_dataset

PERIOD = 60.0 / 496.0


def signal_frame(n: int, rate: float, t0: float = 0.0) -> pd.DataFrame:
    t = t0 + np.arange(n) / rate
    return pd.DataFrame({"time [s]": t, "a_y3 [m/s^2]": np.sin(50 * t), "a3 [m/s^2]": np.cos(70 * t)})


def write_frame(path, df: pd.DataFrame, time_fmt: str = "%.12g") -> None:
    """CSV with the time column printed by ``time_fmt`` (as monitoring systems do)."""
    out = df.copy()
    out["time [s]"] = [time_fmt % v for v in out["time [s]"]]
    out.to_csv(path, index=False, float_format="%.10g")


# ---------------------------------------------------------------------- the clock
def test_nine_significant_digits_are_a_rounded_uniform_clock(tmp_path, caplog):
    rate = 51_200.0
    df = signal_frame(3 * math.ceil(PERIOD * rate), rate, t0=55.0)  # 55 s in: the last digit is 1e-7 s
    path = tmp_path / "rounded.csv"
    write_frame(path, df, "%.9g")
    printed = pd.read_csv(path)["time [s]"].to_numpy()
    dev = np.max(np.abs(np.diff(printed) * rate - 1))
    assert dev > 1e-3  # what the interval test alone calls irregular
    with caplog.at_level(logging.WARNING, logger="xh_dae"):
        ds = load_dataset(path, period=PERIOD)
    assert not ds.resampled and ds.warnings == [] and "irregular" not in caplog.text
    assert ds.clock["kind"] == "rounded uniform" and ds.clock["digits"].startswith("9 significant")
    assert ds.clock["max_deviation_s"] <= 0.5e-7 * 1.01
    np.testing.assert_allclose(ds.time, df["time [s]"].to_numpy(), rtol=0, atol=1e-10)
    assert ds.dt == pytest.approx(1 / rate, rel=1e-9)
    assert ds.n == len(df)  # the samples as they are, not resampled


def test_fixed_decimals_are_recognised_too():
    t = 3.0 + np.arange(20_000) / 48_000.0
    printed = np.round(t, 6)  # "%.6f": the last digit is 1e-6 s, 4.8 % of the interval
    clock = uniform_clock(printed)
    assert clock is not None
    t0, dt, info = clock
    assert dt == pytest.approx(1 / 48_000.0, rel=1e-9) and t0 == pytest.approx(3.0, abs=1e-9)
    assert info["half_unit_s"] == pytest.approx(5e-7)


def test_truly_irregular_sampling_still_resamples_with_a_warning(tmp_path, caplog):
    rate = 51_200.0
    df = signal_frame(3 * math.ceil(PERIOD * rate), rate, t0=55.0)
    rng = np.random.default_rng(1)
    df["time [s]"] += rng.uniform(-1e-6, 1e-6, len(df))  # 5 % jitter, 20x the printed half unit
    path = tmp_path / "jitter.csv"
    write_frame(path, df, "%.9g")
    with caplog.at_level(logging.WARNING, logger="xh_dae"):
        ds = load_dataset(path, period=PERIOD)
    assert ds.resampled and ds.clock["kind"] == "resampled"
    assert "irregular sampling" in ds.warnings[0] and "irregular sampling" in caplog.text
    assert uniform_clock(pd.read_csv(path)["time [s]"].to_numpy()) is None


@pytest.mark.parametrize("unit, factor, rate_text, fix", [
    ("ms", 1e3, "sampling rate of 10 Hz", "divide it by 1000"),
    ("\u00b5s", 1e6, "sampling rate of 0.01 Hz", "divide it by 1000000"),
])
def test_time_in_ms_or_us_exits_3_naming_rate_unit_and_fix(tmp_path, capsys, unit, factor, rate_text, fix):
    df = signal_frame(2500, 10_000.0)
    df["time [s]"] *= factor
    path = tmp_path / "ms.csv"
    write_frame(path, df)
    out = tmp_path / "out"
    assert fit_main([str(path), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert rate_text in err and f"the times look like {unit} (10000 Hz if they are)" in err and fix in err
    assert not out.exists()


def test_fast_reader_gives_the_checking_readers_values(tmp_path):
    """The C-parser path and the checking reader read the same numbers (blank lines included)."""
    df = signal_frame(3000, 10_000.0)
    text = df.to_csv(index=False, float_format="%.15g")
    lines = text.splitlines()
    path = tmp_path / "blank.csv"
    path.write_text("\n".join(lines[:500] + ["", "  "] + lines[500:]) + "\n\n")
    ds = load_dataset(path, period=PERIOD)
    raw = _read_text_table(path)
    for c in ("a_y3 [m/s^2]", "a3 [m/s^2]"):
        assert np.array_equal(ds.channels[c], _numeric(raw, c, "x"))
    assert ds.n == 3000


# ---------------------------------------------------------------------- units
def test_g_in_the_column_name_is_scaled_and_accel_units_applies_to_all(tmp_path, caplog):
    df = signal_frame(2500, 10_000.0).rename(columns={"a_y3 [m/s^2]": "a_y3 [g]"})
    path = tmp_path / "g.csv"
    write_frame(path, df)
    ds = load_dataset(path, period=PERIOD)
    assert ds.channel_names == ["a_y3 [m/s^2]", "a3 [m/s^2]"]  # a_y3 [g] is the model channel a_y3
    np.testing.assert_allclose(ds.channels["a_y3 [m/s^2]"], G0 * df["a_y3 [g]"].to_numpy(), rtol=1e-9)
    np.testing.assert_allclose(ds.channels["a3 [m/s^2]"], df["a3 [m/s^2]"].to_numpy(), rtol=1e-9)
    assert ds.accel_units == "a_y3 [m/s^2]: g, a3 [m/s^2]: m/s^2"
    assert ds.columns["a_y3 [m/s^2]"] == "a_y3 [g]"
    # an explicit --accel-units is used for every channel; a contradiction is a warning
    with caplog.at_level(logging.WARNING, logger="xh_dae"):
        both = load_dataset(path, period=PERIOD, accel_units="g")
    np.testing.assert_allclose(both.channels["a3 [m/s^2]"], G0 * df["a3 [m/s^2]"].to_numpy(), rtol=1e-9)
    assert both.accel_units == "g" and "says its unit is m/s^2, --accel-units says g" in caplog.text
    # a mapped column carries its unit too
    mapped = df.rename(columns={"a_y3 [g]": "accY [g]"})
    write_frame(path, mapped)
    ds = load_dataset(path, period=PERIOD, channels={"a_y3": "accY [g]"}, use=["a_y3"])
    np.testing.assert_allclose(ds.channels["a_y3 [m/s^2]"], G0 * mapped["accY [g]"].to_numpy(), rtol=1e-9)


# ---------------------------------------------------------------------- windows
RATE = 10_000.0


@pytest.fixture
def record(tmp_path):
    """5.5 revolutions at 10 kHz at 496 rpm (6654 samples, 1209.68 samples per revolution)."""
    path = tmp_path / "five.csv"
    write_frame(path, signal_frame(math.ceil(5.5 * PERIOD * RATE), RATE))
    return load_dataset(path, period=PERIOD)


def test_default_window_is_two_revolutions_and_a_short_record_is_fitted_whole(record, tmp_path):
    assert DEFAULT_REVOLUTIONS == 2
    w = record.window(PERIOD)
    rel = w.time - record.time[0]
    assert w.n == math.ceil(2 * PERIOD * RATE) == 2420 and rel[-1] < 2 * PERIOD
    assert w.window_info["revolutions"] == 2 and w.window_info["record_samples"] == record.n
    short = record.window(PERIOD, "all").window(PERIOD)  # 5.5 revolutions: the default takes 2 ...
    assert short.n == 2420
    path = tmp_path / "short.csv"  # ... and a record shorter than 2 revolutions is fitted whole
    write_frame(path, signal_frame(1800, RATE))
    one = load_dataset(path, period=PERIOD)
    assert one.window(PERIOD).n == 1800 and one.window(PERIOD).window_info["revolutions"] == "all"


@pytest.mark.parametrize("n_rev, start", [(1, 0), (2, 1), (3, 2), (1, 4), ("all", 3)])
def test_window_holds_exactly_its_revolutions(record, n_rev, start):
    w = record.window(PERIOD, n_rev, start)
    rel_all = record.time - record.time[0]
    end = (start + n_rev) * PERIOD if n_rev != "all" else np.inf
    expected = np.flatnonzero((rel_all >= start * PERIOD - 1e-12) & (rel_all < end - 1e-12))
    assert w.n == expected.size and w.window_info["first_sample"] == expected[0]
    np.testing.assert_array_equal(w.time, record.time[expected])
    np.testing.assert_array_equal(w.channels["a3 [m/s^2]"], record.channels["a3 [m/s^2]"][expected])
    assert w.window_info["start_revolution"] == start


@pytest.mark.parametrize("n_rev, start, error, message", [
    (5, 1, DataError, "asks for revolutions 1-5, but the record holds 5.501 revolutions"),
    (6, 0, DataError, "asks for revolutions 0-5"),
    (None, 5, DataError, "--start-revolution 5 is beyond the record"),
    (0, 0, UsageError, "must be a positive integer or 'all'"),
    ("two", 0, UsageError, "is not a number of revolutions"),
    (1, -1, UsageError, "must be an integer >= 0"),
])
def test_window_errors_name_the_record(record, n_rev, start, error, message):
    with pytest.raises(error, match=None) as info:
        record.window(PERIOD, n_rev, start)
    assert message in str(info.value)


def test_xh_fit_window_beyond_the_record_exits_3_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "rec.csv"
    write_frame(path, signal_frame(math.ceil(3.2 * PERIOD * RATE), RATE))
    out = tmp_path / "out"
    assert fit_main([str(path), "--out", str(out), "--revolutions", "3", "--start-revolution", "1"]) == 3
    err = capsys.readouterr().err
    assert "asks for revolutions 1-3, but the record holds 3.2 revolutions" in err and "hint:" in err
    assert not out.exists()
    assert fit_main([str(path), "--out", str(out), "--revolutions", "x"]) == 2


# ---------------------------------------------------------------------- bounded memory
SPEED = 500.0  # rpm: 0.12 s, whole samples per revolution
TRUTH = {"subsidence": 2.4e-4, "reciprocating_mass": 72.0, "rod_youngs_modulus": 1.85e11}


@pytest.fixture(scope="module")
def long_record(tmp_path_factory):
    """20 s at 20 kHz (400 000 samples, 166.7 revolutions): one noise-free revolution of the DAE
    tiled, 2 % noise, no crank-angle column, phase 30 deg, time printed with 9 digits."""
    from xh_dae.estimation import synthesize
    from xh_dae.parameters import load_parameter_set

    rate = 20_000.0
    params = load_parameter_set("default").updated({**TRUTH, "speed_rpm": SPEED})
    table, _ = synthesize(params, noise=0.0, rate=rate, cycles=1, phase=math.radians(30), crank_angle=False)
    per_rev = round(60 / SPEED * rate)
    assert len(table) == per_rev == 2400
    n = int(20 * rate)
    rng = np.random.default_rng(5)
    df = pd.DataFrame({"time [s]": np.arange(n) / rate})
    for c in ("a_y3 [m/s^2]", "a3 [m/s^2]"):
        clean = np.tile(table[c].to_numpy(), n // per_rev + 1)[:n]
        df[c] = clean + 0.02 * np.sqrt(np.mean(clean ** 2)) * rng.standard_normal(n)
    path = tmp_path_factory.mktemp("long") / "long.csv"
    write_frame(path, df, "%.9g")
    return path, params


def _count_simulated(monkeypatch):
    from xh_dae.estimation.simulate import Simulator

    sizes = []
    orig = Simulator.simulate

    def counting(self, pset, times, channels, rates=False):
        sizes.append(len(times))
        return orig(self, pset, times, channels, rates=rates)

    monkeypatch.setattr(Simulator, "simulate", counting)
    return sizes


def test_a_long_record_is_not_simulated_whole(long_record, monkeypatch):
    """fit() builds its problem on the default window: 2 revolutions, 9 600 residuals of 800 000."""
    from xh_dae.estimation import fit
    from xh_dae.estimation.optimiser import Optimiser

    path, params = long_record
    data = load_dataset(path, period=0.12)
    assert data.n == 400_000 and not data.resampled and data.warnings == []
    seen = {}

    def capture(self, problem, progress=None):
        seen["problem"] = problem
        problem.residual(problem.pvec.u0())
        raise RuntimeError("stop after one residual")

    monkeypatch.setattr(Optimiser, "run", capture)
    sizes = _count_simulated(monkeypatch)
    with pytest.raises(RuntimeError, match="stop after one residual"):
        fit(data, params)
    problem = seen["problem"]
    # 2 channels x the window's 4 800 samples, then one prior row per channel's gain
    assert problem.data.n == 2 * 2400 and problem.n_residuals == 2 * 2 * 2400 + 2
    assert sizes and max(sizes) <= 2 * 2400  # the folded grid of the window, no more
    with pytest.raises(RuntimeError):
        fit(data, params, revolutions=3, start_revolution=100)
    assert seen["problem"].data.n == 3 * 2400
    assert seen["problem"].data.time[0] == pytest.approx(100 * 0.12, abs=1e-9)


def test_spread_refits_blocks_spread_over_the_record_in_bounded_memory(long_record, monkeypatch):
    """8 one-revolution blocks over 166 revolutions, one stacked simulation of 8 x 2400 samples
    per point (1 + 3 for the Jacobian); every block's d within 4 standard errors of the truth."""
    from xh_dae.estimation.parameters import DERIVED
    from xh_dae.estimation.spread import block_spread, block_starts

    path, params = long_record
    data = load_dataset(path, period=0.12)
    truth = params.updated(TRUTH)
    ei = DERIVED["rod_bending_stiffness"].from_target(TRUTH["rod_youngs_modulus"], truth)
    values = {"subsidence": 2.4e-4, "reciprocating_mass": 72.0, "rod_bending_stiffness": ei,
              "phase": math.radians(30)}
    main = SimpleNamespace(estimates={k: SimpleNamespace(value=v) for k, v in values.items()},
                           settings={"simulation": {"rtol": 1e-8, "warmup_revolutions": 1}},
                           dataset={"t_start_s": float(data.time[0])})
    sizes = _count_simulated(monkeypatch)
    spread = block_spread(data, params, main, None)
    assert block_starts(166, 1, 8) == [b["start_revolution"] for b in spread.blocks]
    assert [b["start_revolution"] for b in spread.blocks] == [0, 24, 47, 71, 94, 118, 141, 165]
    assert len(sizes) == 4 and max(sizes) <= 8 * 2400 and spread.simulations == 4
    for b in spread.blocks:
        assert b["ok"] and b["method"] == "Gauss-Newton step" and b["samples"] == 2400
        d = b["estimates"]["subsidence"]
        assert abs(d["value"] - 2.4e-4) < 4 * d["stderr"]
        assert b["phase_deg"] == pytest.approx(30.0, abs=0.05)  # a whole number of revolutions later
    summary = spread.to_dict()
    assert summary["blocks_fitted"] == 8 and summary["std"] > 0
    assert 0.3 < summary["std_over_stderr"] < 2.5
    json.dumps(summary)


def test_xh_fit_window_options_and_spread_in_fit_json(tmp_path, capsys):
    """End to end on 5 revolutions at 10 kHz: --start-revolution 1 --revolutions 2 fits samples
    1200 ... 3599, --spread 3 re-fits revolutions 0, 2 and 4 into fit.json and fit.png."""
    from xh_dae.cli.synth import main as synth_main

    path = tmp_path / "five.csv"
    sets = ["--set", f"speed_rpm={SPEED:g}", "--set", "subsidence=2.4e-4", "--set", "reciprocating_mass=72",
            "--set", "rod_youngs_modulus=1.85e11"]
    assert synth_main(sets + ["--noise", "0.02", "--seed", "3", "--cycles", "5", "--rate", "10000",
                              "--no-crank-angle", "--out", str(path), "-q"]) == 0
    out = tmp_path / "fit"
    code = fit_main([str(path), "--out", str(out), "--json", "--no-init", "--start-revolution", "1",
                     "--revolutions", "2", "--spread", "3", "-q"] + sets)
    assert code in (0, 1)
    summary = json.loads((out / "fit.json").read_text())
    win = summary["dataset"]["window"]
    assert (win["first_sample"], win["samples"], win["record_samples"]) == (1200, 2400, 6000)
    assert summary["n_residuals"] == 2 * 2400 + 2  # 2 channels x 2 400 samples, a gain prior row each
    assert summary["configuration"]["revolutions"] == "2" and summary["configuration"]["start_revolution"] == 1
    sp = summary["d_spread"]
    assert [b["start_revolution"] for b in sp["blocks"]] == [0, 2, 4] and sp["blocks_fitted"] == 3
    assert sp["unit"] == "m" and sp["std"] > 0
    assert (out / "fit.png").is_file()
    capsys.readouterr()


def test_spread_refits_a_block_in_full_when_the_step_is_not_small(long_record):
    """Started 2.4 um (1 %) away from the truth, the Gauss-Newton step exceeds LINEAR_STEP (1 um of
    d): each block is re-fitted by least squares on its own and recovers d."""
    from xh_dae.estimation.parameters import DERIVED
    from xh_dae.estimation.spread import SpreadOptions, block_spread

    path, params = long_record
    data = load_dataset(path, period=0.12)
    ei = DERIVED["rod_bending_stiffness"].from_target(TRUTH["rod_youngs_modulus"], params)
    values = {"subsidence": 2.424e-4, "reciprocating_mass": 72.0, "rod_bending_stiffness": ei,
              "phase": math.radians(30)}
    main = SimpleNamespace(estimates={k: SimpleNamespace(value=v) for k, v in values.items()},
                           settings={"simulation": {"rtol": 1e-8, "warmup_revolutions": 1}},
                           dataset={"t_start_s": float(data.time[0])})
    spread = block_spread(data, params, main, None, spread=SpreadOptions(blocks=2))
    assert [b["start_revolution"] for b in spread.blocks] == [0, 165]
    for b in spread.blocks:
        assert b["ok"] and b["method"] == "least squares" and b["evaluations"] <= 12
        d = b["estimates"]["subsidence"]
        assert abs(d["value"] - 2.4e-4) < 4 * d["stderr"]
