"""Keyphasor, varying speed and measured pressure columns (issue 10, items 1-2).

Reference values and where they come from:

* Pulse times: :func:`~xh_dae.estimation.synth.keyphasor_signal` crosses half its high level at
  exactly the keyphasor angle (a linear ramp centred there), and the crank angle of the drive
  :class:`~xh_dae.physics.drive.SpeedProfile` is a closed form, so the times where it crosses
  angle + 2πk are the reference (independently: :func:`scipy.optimize.brentq` on the closed form).
* The crank angle from the pulses is compared with the closed-form angle of the drive.
* A card built from samples of a known card (:meth:`PressureCard.from_samples`) is compared with
  that card: linear interpolation of a 3600-point card, sampled and binned at 0.3 deg.
* Errors: one message naming the time of the bad pulse, exit code 3; option errors exit code 2.
* Bias of d under a ±2 % speed swing, with and without the keyphasor, and the pressure-column fit
  against the ideal cycle: slow tests (full fits), figures in their docstrings.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from xh_dae import columns as C
from xh_dae.cli.fit import main as fit_main
from xh_dae.errors import DataError
from xh_dae.estimation.dataset import load_dataset
from xh_dae.estimation.keyphasor import Keyphasor, rising_edges
from xh_dae.estimation.synth import KEYPHASOR_VOLTS, keyphasor_signal
from xh_dae.models.compressor_dae import structure_of
from xh_dae.physics.drive import SpeedProfile
from xh_dae.physics.pressure_card import PressureCard

OMEGA = 496 * math.pi / 30  # default parameter set [rad/s]
RATE = 10_000.0


def record(duration: float, profile: SpeedProfile, angle: float = 0.0, t_dae0: float = 0.0, noise: float = 0.0,
           seed: int = 0) -> pd.DataFrame:
    """A frame with time, a keyphasor at ``angle`` and a dummy acceleration, under ``profile``."""
    t = np.arange(int(duration * RATE)) / RATE
    theta = profile.angle(t + t_dae0, OMEGA)
    kp = keyphasor_signal(theta, angle) + noise * KEYPHASOR_VOLTS * np.random.default_rng(seed).standard_normal(t.size)
    return pd.DataFrame({C.TIME: t, C.KEYPHASOR: kp, C.A_Y3: np.sin(theta), "true [rad]": theta})


# ---------------------------------------------------------------------- drive and pulses
def test_speed_profile_crossings_match_brentq_and_speed_swing():
    prof = SpeedProfile(0.02, 6.0)
    times = prof.crossing_times(0.3, 0.0, 1.0, OMEGA)
    ref = [brentq(lambda t, k=k: prof.angle(t, OMEGA) - 0.3 - 2 * math.pi * k, 0.0, 1.2) for k in range(times.size)]
    assert np.max(np.abs(times - ref)) < 1e-12
    t = np.linspace(0, 10, 20001)
    w = prof.speed(t, OMEGA)
    # closed form: the speed swings by +-F about the mean, and θ' = speed (central differences)
    assert abs(w.max() / OMEGA - 1.02) < 1e-6 and abs(w.min() / OMEGA - 0.98) < 1e-6
    h = 1e-6
    assert np.max(np.abs((prof.angle(t + h, OMEGA) - prof.angle(t - h, OMEGA)) / (2 * h) - w)) < 1e-6 * OMEGA


def test_default_model_structure_unchanged_by_the_drive_option(default_params):
    base = structure_of(default_params)
    assert structure_of(default_params, drive=None) == base
    assert structure_of(default_params, drive=SpeedProfile(0.0)) == base  # no swing: constant speed
    varied = structure_of(default_params, drive=SpeedProfile(0.02, 6.0))
    assert varied != base and varied.name.startswith(base.name) and "drv" in varied.name


@pytest.mark.parametrize("noise", [0.0, 0.03])
def test_pulse_times_and_crank_angle_from_a_keyphasor(noise):
    prof = SpeedProfile(0.02, 6.0)
    df = record(1.0, prof, angle=math.radians(30), t_dae0=0.37, noise=noise)
    kp = Keyphasor.from_signal(df[C.TIME].to_numpy(), df[C.KEYPHASOR].to_numpy(), math.radians(30))
    ref = prof.crossing_times(math.radians(30), 0.37, 1.37, OMEGA) - 0.37
    assert kp.pulse_times.size == ref.size  # noisy: one edge per pulse (hysteresis)
    # clean: the ramp is linear in θ, so the interpolated crossing is exact to the curvature of θ(t);
    # noisy: jitter sigma = noise x ramp time (2 deg at ~52 rad/s: 0.67 ms) = 20 us, bound 4 sigma
    ramp_s = math.radians(2.0) / OMEGA
    assert np.max(np.abs(kp.pulse_times - ref)) < (1e-8 if noise == 0 else 4 * noise * ramp_s)
    theta = kp.crank_angle(df[C.TIME].to_numpy())
    err = theta - df["true [rad]"].to_numpy()
    err -= 2 * np.pi * np.round(err[0] / (2 * np.pi))
    inside = ((df[C.TIME] >= kp.pulse_times[0]) & (df[C.TIME] <= kp.pulse_times[-1])).to_numpy()
    middle = ((df[C.TIME] >= kp.pulse_times[2]) & (df[C.TIME] <= kp.pulse_times[-3])).to_numpy()
    # not-a-knot spline through once-per-revolution pulses of a speed swinging with a 6-revolution
    # period: interior error ~ (2 pi / K)^4 F K / 384 = 4e-4 rad = 0.02 deg (cubic-spline bound),
    # larger towards the ends (measured per interval 0.15, 0.07, 0.013, 0.003, 0.017, 0.056, 0.12 deg);
    # noise adds the pulse jitter (0.06 deg per 20 us)
    extra = 0.0 if noise == 0 else 4 * noise * math.degrees(math.radians(2.0))
    assert np.degrees(np.max(np.abs(err[middle]))) < 0.03 + extra
    assert np.degrees(np.max(np.abs(err[inside]))) < 0.2 + extra
    speeds = kp.speeds
    assert np.all(np.abs(speeds / OMEGA - 1) < 0.02) and np.ptp(speeds) / OMEGA > 0.02


def test_rising_edges_of_a_square_pulse_are_half_way_between_samples():
    t = np.arange(100) * 1e-4
    x = np.where((t > 0.00205) & (t < 0.004), 1.0, 0.0)  # rises between samples 20 and 21
    edges = rising_edges(t, x)
    assert edges.tolist() == pytest.approx([0.00205])  # 50 % level: midway by linear interpolation


@pytest.mark.parametrize("edit, words", [
    ("drop", "missing pulse: none between t = "),
    ("extra", "extra or too-close pulse at t = "),
    ("single", "1 rising edge(s) found (at t = "),
    ("flat", "is constant"),
])
def test_bad_pulses_name_the_time_and_exit_3(tmp_path, capsys, edit, words):
    prof = SpeedProfile(0.0)
    df = record(0.7, prof, angle=0.0, t_dae0=0.05)
    t = df[C.TIME].to_numpy()
    pulses = prof.crossing_times(0.0, 0.05, 0.75, OMEGA) - 0.05
    kp = df[C.KEYPHASOR].to_numpy().copy()
    if edit == "drop":  # the third pulse is missing
        kp[(t > pulses[2] - 0.005) & (t < pulses[2] + 0.03)] = 0.0
        bad = pulses[1]
    elif edit == "extra":  # a spurious pulse 40 % of a revolution after the second
        t_x = pulses[1] + 0.4 * (pulses[2] - pulses[1])
        kp[(t >= t_x) & (t < t_x + 0.002)] = KEYPHASOR_VOLTS
        bad = t_x
    elif edit == "single":
        kp[t > pulses[0] + 0.03] = 0.0
        bad = pulses[0]
    else:
        kp[:] = 5.0
        bad = None
    df[C.KEYPHASOR] = kp
    path = tmp_path / "kp.csv"
    df.drop(columns=["true [rad]"]).to_csv(path, index=False)
    with pytest.raises(DataError, match="keyphasor") as err:
        load_dataset(path, keyphasor=C.KEYPHASOR)
    assert words in err.value.message
    if bad is not None:  # the time named is the bad pulse's (to a sample interval)
        named = float(re.search(r"t = ([0-9.e+-]+) s", err.value.message).group(1))
        assert abs(named - bad) <= 1.0 / RATE
    code = fit_main([str(path), "--keyphasor", C.KEYPHASOR, "--out", str(tmp_path / "out")])
    assert code == 3 and words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_keyphasor_crank_angles_and_window_by_measured_revolutions(tmp_path):
    prof = SpeedProfile(0.02, 6.0)
    df = record(0.9, prof, t_dae0=0.2)
    path = tmp_path / "kp.csv"
    df.drop(columns=["true [rad]"]).assign(**{C.CRANK_ANGLE: 0.0}).to_csv(path, index=False)
    ds = load_dataset(path, period=60 / 496, keyphasor=C.KEYPHASOR)
    # the keyphasor wins over the crank-angle column (all zeros here): its angles are the drive's
    err = ds.crank_angle - df["true [rad]"].to_numpy()
    tp = ds.keyphasor.pulse_times
    inside = (ds.time >= tp[0]) & (ds.time <= tp[-1])
    err -= 2 * np.pi * np.round(err[inside][0] / (2 * np.pi))
    assert np.degrees(np.max(np.abs(err[inside]))) < 0.3  # 7 pulses: end intervals as in the test above
    w = ds.window(60 / 496, 2, 1)  # revolutions 1-2: from pulse 1 (θ = 2π) to pulse 3 (θ = 6π)
    step = OMEGA * 1.03 / RATE  # one sample's crank angle at the highest speed
    assert 2 * np.pi <= w.crank_angle[0] < 2 * np.pi + step
    assert 6 * np.pi - step <= w.crank_angle[-1] < 6 * np.pi
    assert ds.complete_revolutions(60 / 496) == tp.size - 1
    d = ds.describe()["keyphasor"]
    assert d["pulses"] == len(d["revolutions"]) + 1 and {"speed_rpm", "speed_rad_s"} <= set(d["revolutions"][0])



def test_block_spread_refuses_a_keyphasor_record(tmp_path, default_params):
    # the blocks are folded at constant speed: a measured speed swing would read as a machine change
    from xh_dae.errors import UsageError
    from xh_dae.estimation.spread import block_spread

    df = record(0.9, SpeedProfile(0.02, 6.0), t_dae0=0.2)
    path = tmp_path / "kp.csv"
    df.drop(columns=["true [rad]"]).to_csv(path, index=False)
    ds = load_dataset(path, period=60 / 496, keyphasor=C.KEYPHASOR)
    with pytest.raises(UsageError, match="keyphasor record"):
        block_spread(ds, default_params, None, None)

# ---------------------------------------------------------------------- pressure columns
def test_card_from_samples_reproduces_the_card_it_was_sampled_from(default_params):
    deg = np.arange(3600) * 0.1
    p = 3e5 + 2e5 * np.sin(np.radians(deg)) ** 2 + 1e4 * np.sin(np.radians(7 * deg))
    card = PressureCard.from_arrays(deg, p)
    k = np.arange(3630)  # 3 revolutions at 10 kHz, speed off by up to 1 % (uneven angles)
    theta = 0.2 + OMEGA * k / RATE * (1 + 0.01 * np.sin(k / 500))
    p_s, _ = card.pressures(theta)
    built = PressureCard.from_samples(theta, p_s)
    # one bin per sample of a revolution: 3630 samples over 3.0 revolutions, all bins filled
    assert built.theta.size == int(theta.size / ((theta.max() - theta.min()) / (2 * np.pi)))
    grid = np.linspace(0, 2 * np.pi, 5001)
    # bins of 0.3 deg averaging a smooth card: the error is the curvature over half a bin, < 1e-4 of the range
    err = np.max(np.abs(built.pressures(grid)[0] - card.pressures(grid)[0]))
    assert err < 1e-4 * np.ptp(p)


def _pressure_frame(unit: str = "bar", negative: bool = False) -> pd.DataFrame:
    t = np.arange(int(0.3 * RATE)) / RATE
    theta = OMEGA * t
    p = 2.0 + np.sin(theta) ** 2
    if negative:
        p[100] = -0.5
    return pd.DataFrame({C.TIME: t, C.CRANK_ANGLE: np.degrees(np.mod(theta, 2 * np.pi)), C.A_Y3: np.sin(theta),
                         f"p_head [{unit}]" if unit else "p_head": p})


def test_pressure_columns_units_from_the_header_or_the_option(tmp_path):
    path = tmp_path / "p.csv"
    _pressure_frame("bar").to_csv(path, index=False)
    ds = load_dataset(path, pressure="p_head [bar]")
    assert ds.pressures[C.P_HEAD][0] == pytest.approx(2.0e5)  # 1 bar = 1e5 Pa
    path2 = tmp_path / "p2.csv"
    _pressure_frame("").to_csv(path2, index=False)
    ds = load_dataset(path2, pressure="p_head", pressure_units="psi")
    assert ds.pressures[C.P_HEAD][0] == pytest.approx(2.0 * 6894.757293168361)  # 1 psi (NIST SP 811)


@pytest.mark.parametrize("unit, argv, code, words", [
    ("", ["--pressure", "p_head"], 3, "names no unit"),
    ("kPa", ["--pressure", "p_head [kPa]"], 3, "unknown unit"),
    ("bar", ["--pressure", "p_head [bar]", "--pressure-units", "psi"], 2, "contradicts"),
    ("neg", ["--pressure", "p_head [bar]"], 3, "negative pressure -0.5 bar"),
    ("bar", ["--pressure-units", "bar"], 2, "need --pressure"),
    ("bar", ["--keyphasor-angle", "10"], 2, "needs --keyphasor"),
    ("bar", ["--pressure", "p_head [bar]", "--pressure-crank-end", "p_head [bar]"], 3, "single-acting"),
    ("nocrank", ["--pressure", "p_head [bar]"], 3, "need the crank angle"),
    ("bar", ["--keyphasor", "k", "--spread", "4"], 2, "--spread with --keyphasor"),
])
def test_pressure_and_keyphasor_option_errors(tmp_path, capsys, unit, argv, code, words):
    df = _pressure_frame("bar" if unit in ("neg", "nocrank") else unit, negative=unit == "neg")
    if unit == "nocrank":
        df = df.drop(columns=[C.CRANK_ANGLE])
    path = tmp_path / "p.csv"
    df.to_csv(path, index=False)
    assert fit_main([str(path), *argv, "--no-init", "--out", str(tmp_path / "o")]) == code
    assert words in capsys.readouterr().err


def test_batch_refuses_keyphasor(tmp_path, capsys):
    assert fit_main(["--batch", str(tmp_path / "*.csv"), "--keyphasor", "k"]) == 2
    assert "single file" in capsys.readouterr().err


# ---------------------------------------------------------------------- the DAE at a varying speed
def test_synth_speed_variation_drives_the_dae_and_writes_the_keyphasor(default_params):
    """The DAE turns at the prescribed speed: its horizontal acceleration is the closed-form
    kinematics at varying speed, a3 = x3''(θ) θ̇² + x3'(θ) θ̈ (x3' = v3/ω, x3'' = a3/ω² of
    :func:`~xh_dae.physics.kinematics.crosshead_kinematics` at any ω), not the constant-speed
    a3 at the same angles; and the keyphasor written rises where the drive crosses the angle."""
    from xh_dae.estimation.synth import synthesize
    from xh_dae.physics.kinematics import crosshead_kinematics

    table, truth = synthesize(default_params, noise=0.0, rate=5000.0, cycles=3, speed_variation=0.03,
                              speed_period=3.0, keyphasor=True, keyphasor_angle=math.radians(45))
    prof = SpeedProfile(0.03, 3.0)
    t = table[C.TIME].to_numpy()
    t_dae = t + 3 * 60 / 496  # three warm-up revolutions of the mean period
    theta = prof.angle(t_dae, OMEGA)
    assert np.max(np.abs(np.radians(table[C.CRANK_ANGLE].to_numpy()) - np.mod(theta, 2 * np.pi))) < 1e-9
    w = prof.speed(t_dae, OMEGA)
    h = 1e-6
    wdot = (prof.speed(t_dae + h, OMEGA) - prof.speed(t_dae - h, OMEGA)) / (2 * h)
    k = crosshead_kinematics(theta, default_params, omega=1.0)  # x3'(θ), x3''(θ)
    a3_varying = k.a3 * w ** 2 + k.v3 * wdot
    a3_constant = crosshead_kinematics(theta, default_params).a3
    a3 = table[C.A3].to_numpy()
    scale = np.max(np.abs(a3_varying))
    # median: the impacts kick x3 through the conrod (spikes of up to 12 % of the peak at a few samples)
    med_varying = np.median(np.abs(a3 - a3_varying))
    med_constant = np.median(np.abs(a3 - a3_constant))
    assert med_varying < 2e-3 * scale and med_constant > 10 * med_varying
    kp = Keyphasor.from_signal(t, table[C.KEYPHASOR].to_numpy(), math.radians(45))
    assert np.max(np.abs(kp.pulse_times - np.asarray(truth["keyphasor"]["pulse_times_s"]))) < 1e-7
    print(f"a3 median off the varying-speed kinematics {med_varying:.3g}, off the constant-speed one "
          f"{med_constant:.3g} m/s^2 (peak {scale:.4g})")
    assert truth["speed_variation"] == {"fraction": 0.03, "period_revolutions": 3.0}


@pytest.mark.parametrize("argv, words", [
    (["--speed-variation", "0.7"], "must be in [0, 0.5)"),
    (["--speed-variation", "0.02", "--speed-period", "0.5"], "must be >= 1 revolution"),
])
def test_synth_speed_option_errors(tmp_path, capsys, argv, words):
    from xh_dae.cli.synth import main as synth_main

    out = tmp_path / "s.csv"
    assert synth_main([*argv, "--out", str(out)]) == 2
    assert words in capsys.readouterr().err and not out.exists()


# ---------------------------------------------------------------------- initialisation of a keyphasor record
def test_initialisation_bins_a_measured_drive_model_like_the_data():
    """A keyphasor record's initialisation simulates at the samples' own times and bins the model
    like the data (:meth:`~xh_dae.estimation.initialise.Smoothed.binned`). Reference: the mean of
    the samples in each 1-degree bin, computed here by a loop; empty bins linearly interpolated
    between their filled neighbours (periodic)."""
    from types import SimpleNamespace

    from xh_dae.estimation.initialise import InitOptions, Smoothed

    rng = np.random.default_rng(4)
    theta = np.sort(rng.uniform(0.0, 4 * math.pi, 500))  # two revolutions, uneven: some bins empty
    theta = theta[(np.mod(theta, 2 * math.pi) < math.radians(100)) | (np.mod(theta, 2 * math.pi) > math.radians(103))]
    data = SimpleNamespace(crank_angle=theta, time=theta / OMEGA, channels={"a": np.cos(theta)})
    problem = SimpleNamespace(data=data, pvec=SimpleNamespace(has_phase=False), omega=OMEGA,
                              channels=["a"], sigma={"a": 1.0})
    feat = Smoothed(problem, InitOptions(points=360))
    y = np.sin(3 * theta) + theta  # not periodic: the two revolutions' samples differ
    got = feat.binned(y)
    k = np.floor(np.mod(theta, 2 * math.pi) / (2 * math.pi) * 360 + 0.5).astype(int) % 360
    filled = [j for j in range(360) if np.any(k == j)]
    means = {j: float(np.mean(y[k == j])) for j in filled}
    assert 360 - len(filled) >= 3  # the 100-103 deg gap at least
    for j in filled:
        assert got[j] == pytest.approx(means[j], rel=1e-12, abs=1e-12)
    gap = [j for j in range(360) if j not in means]
    j = gap[len(gap) // 2]
    lo = max(f for f in filled if f < j)
    hi = min(f for f in filled if f > j)
    expect = means[lo] + (means[hi] - means[lo]) * (j - lo) / (hi - lo)
    assert got[j] == pytest.approx(expect, rel=1e-12)
