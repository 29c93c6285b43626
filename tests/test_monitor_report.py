"""``xh-report monitor``: segment table, impact detection, fit.json reader, CLI, the page in a browser.

Where the reference values come from:

* segment table: a hand computation on a signal of 1 m/s² with single-sample spikes of known size
  at known angles (100 samples per segment: RMS = sqrt((99 · 1 + A²) / 100));
* detection on a synthetic pulse train: the pulses are built to start at known angles
  (a(s) = A s^1.5 e^(1 - s) for s > 0, the Hertz-like start of a contact pulse);
* detection on ``xh-synth`` data: the contact-guide DAE's impact angles (contact starts) of the
  same parameter set, which the monitor computes itself (issue 11: within 0.5°);
* the fitted parameter set: E = E·I / (π D⁴ / 64), the fit's rule for the derived stiffness;
* the rod-load reversal from the record's (noise-free, model) pressure columns: the polytropic
  cycle's reversal of :func:`~xh_dae.physics.rodload.rod_load_reversal`.
"""

import json
import math
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from xh_dae.analysis import segments as S
from xh_dae.analysis.impacts_detected import circular_difference_deg, detect_impacts, nearest_model_impacts
from xh_dae.cli.report import main as report_main
from xh_dae.errors import DataError
from xh_dae.parameters import load_parameter_set


# ---------------------------------------------------------------- segment table
def _spiky_record():
    """Two revolutions of 3600 samples at 0.05 + 0.1 k deg, a = 1 m/s^2 and four spikes."""
    deg = 0.05 + 0.1 * np.arange(7200)
    rev = np.repeat([0, 1], 3600)
    a = np.ones(7200)
    b = -np.ones(7200)
    spikes = {(0, 100.05): 50.0, (0, 205.05): -30.0, (1, 100.55): 80.0, (1, 355.05): 20.0}
    for (r, ang), v in spikes.items():
        a[r * 3600 + int(round((ang - 0.05) / 0.1))] = v
    return deg, rev, a, b


def test_segment_table_against_hand_computation():
    deg, rev, a, b = _spiky_record()
    t = S.segment_table(deg, rev, {"a_y3 [m/s^2]": a, "a3 [m/s^2]": b})
    assert list(t.columns) == ["revolution", "segment", "start [deg]", "end [deg]", "a_y3 peak [m/s^2]",
                               "a_y3 rms [m/s^2]", "a3 peak [m/s^2]", "a3 rms [m/s^2]"]
    assert len(t) == 3 * 36 and list(t["revolution"][-36:]) == ["all"] * 36

    def row(r, k):
        return t[(t["revolution"] == r) & (t["segment"] == k)].iloc[0]

    # hand computation: 100 samples per segment, 99 of 1 m/s^2 and one spike
    assert row(0, 10)["a_y3 peak [m/s^2]"] == 50.0
    assert row(0, 10)["a_y3 rms [m/s^2]"] == pytest.approx(math.sqrt((99 + 50 ** 2) / 100), rel=1e-12)
    assert row(0, 20)["a_y3 peak [m/s^2]"] == 30.0  # largest |a| of a negative spike
    assert row(1, 10)["a_y3 peak [m/s^2]"] == 80.0
    assert row(1, 35)["a_y3 rms [m/s^2]"] == pytest.approx(math.sqrt((99 + 20 ** 2) / 100), rel=1e-12)
    assert row("all", 10)["a_y3 peak [m/s^2]"] == 80.0
    assert row("all", 10)["a_y3 rms [m/s^2]"] == pytest.approx(math.sqrt((198 + 50 ** 2 + 80 ** 2) / 200),
                                                               rel=1e-12)
    assert row("all", 5)["a_y3 peak [m/s^2]"] == 1.0 and row("all", 5)["a_y3 rms [m/s^2]"] == pytest.approx(1.0)
    assert row(1, 20)["a_y3 peak [m/s^2]"] == 1.0  # the revolution without that spike
    assert (t["a3 peak [m/s^2]"] == 1.0).all()
    assert row(0, 3)["start [deg]"] == 30.0 and row(0, 3)["end [deg]"] == 40.0
    # one channel: no prefix
    one = S.segment_table(deg, rev, {"a_y3 [m/s^2]": a})
    assert list(one.columns)[4:] == ["peak [m/s^2]", "rms [m/s^2]"]


def test_segment_boundaries():
    # segment k covers [10k, 10k + 10): 10.0 is in segment 1, 360 wraps to 0
    assert list(S.segment_index([0.0, 9.999, 10.0, 359.99, 360.0, -0.5, 725.0])) == [0, 0, 1, 35, 0, 35, 0]


def _limits_file(tmp_path, text, name="limits.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_segment_limits_and_exceedances(tmp_path):
    deg, rev, a, b = _spiky_record()
    chans = {"a_y3 [m/s^2]": a, "a3 [m/s^2]": b}
    p = _limits_file(tmp_path, "segment,a_y3 limit [g]\n10,6\n20,\n35,1.0\n")
    lim = S.read_segment_limits(p, list(chans))
    assert list(lim) == ["a_y3 [m/s^2]"]
    assert lim["a_y3 [m/s^2]"][10] == pytest.approx(6 * 9.80665) and np.isnan(lim["a_y3 [m/s^2]"][20])
    t = S.mark_exceedances(S.segment_table(deg, rev, chans), lim, 2)
    exc = t[t["a_y3 exceeded"]]
    # 6 g = 58.8 m/s^2: revolution 1's 80 (and the overall row) in segment 10; 20 > 9.8 in segment 35
    assert sorted(zip(exc["revolution"].astype(str), exc["segment"])) == [
        ("1", 10), ("1", 35), ("all", 10), ("all", 35)]
    assert list(t.columns).index("a_y3 limit [m/s^2]") == list(t.columns).index("a_y3 rms [m/s^2]") + 1


@pytest.mark.parametrize("text, words", [
    ("seg,a_y3 limit [m/s^2]\n1,2\n", "no 'segment' column"),
    ("segment,a_y3 limit [m/s^2]\n36,2\n", "not an integer 0-35"),
    ("segment,a_y3 limit [m/s^2]\n3,2\n3,4\n", "given 2 times"),
    ("segment,a_y9 limit [m/s^2]\n3,2\n", "does not have"),
    ("segment,a_y3 limit [mm/s]\n3,2\n", "unit"),
    ("segment,a_y3 limit [m/s^2]\n3,-1\n", "not a limit >= 0"),
    ("segment,a_y3 limit [m/s^2]\n3,abc\n", "not a limit >= 0"),
    ("segment,a_y3\n3,1\n", "not a limit column"),
])
def test_segment_limits_bad_files(tmp_path, text, words):
    with pytest.raises(DataError, match=words):
        S.read_segment_limits(_limits_file(tmp_path, text), ["a_y3 [m/s^2]", "a3 [m/s^2]"])


# ---------------------------------------------------------------- detection
def test_detect_impacts_on_known_pulses():
    rate, rpm = 10_000.0, 496.0
    omega = rpm * math.pi / 30
    t = np.arange(int(3 * 2 * math.pi / omega * rate)) / rate
    theta = omega * t
    deg = np.degrees(theta)
    onsets = [(40.0, 200.0, 1.0), (163.3, -120.0, 1.2), (281.7, 60.0, 1.5)]  # angle, amplitude, width [deg]
    rng = np.random.default_rng(5)
    a = 3.0 * np.sin(np.radians(7 * deg)) + rng.normal(0, 1.0, t.size)  # background and noise
    true = []
    for rev in range(3):
        for ang, amp, width in onsets:
            s = (deg - (360 * rev + ang)) / width
            pulse = np.where(s > 0, amp * np.clip(s, 0, None) ** 1.5 * np.exp(1 - np.clip(s, 0, 50)), 0.0)
            a = a + pulse
            true.append(ang)
    rev = np.floor(theta / (2 * math.pi)).astype(int)
    d = detect_impacts(theta, a, t, rev)
    assert len(d) == 9
    assert np.abs(circular_difference_deg(d.angle_deg, true)).max() < 0.15
    assert list(d.revolution) == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    # the peak of A s^1.5 e^(1-s) is A (1.5)^1.5 e^(-0.5) at s = 1.5
    np.testing.assert_allclose(d.peak, np.tile([abs(x[1]) * 1.5 ** 1.5 * math.exp(-0.5) for x in onsets], 3),
                               rtol=0.05)
    near, diff = nearest_model_impacts([359.8, 40.3], [0.1, 40.0, 200.0])
    np.testing.assert_allclose(near, [0.1, 40.0])
    np.testing.assert_allclose(diff, [-0.3, 0.3], atol=1e-12)


def _events(impacts):
    from xh_dae.analysis.monitor import ModelEvents

    return ModelEvents([], [], [], list(impacts), list(impacts), [], np.zeros(0), {})


#: the DAE's contact starts for the shipped sample's truth (d = 0.24 mm, m3 = 72 kg, E = 1.85e11 Pa), from
#: ``xh-sim --set subsidence=2.4e-4 --set reciprocating_mass=72 --set rod_youngs_modulus=1.85e11``
SAMPLE_TRUTH_IMPACTS = (6.227, 16.553, 100.424, 111.060, 200.641, 211.076, 336.795)


def test_shipped_sample_angles_revolutions_and_detection(default_params):
    from xh_dae.analysis.monitor import compute_monitor
    from xh_dae.estimation.dataset import load_dataset
    from xh_dae.parameters import data_dir

    data = load_dataset(data_dir() / "samples" / "accel_default.csv")
    truth = default_params.updated(subsidence=2.4e-4, reciprocating_mass=72.0, rod_youngs_modulus=1.85e11)
    # without a phase: a warning, since the record (phase 30 deg) has no crank-angle column
    m0 = compute_monitor(data, truth, events=_events(SAMPLE_TRUTH_IMPACTS))
    assert any("no crank-angle column" in w for w in m0.warnings)
    # with the generator's phase: 2 complete revolutions (2420 samples = 2.0005 revolutions at 496 rpm)
    m = compute_monitor(data, truth, phase=math.radians(30.0), events=_events(SAMPLE_TRUTH_IMPACTS))
    assert m.warnings == [] and m.angles.revolutions == 2
    assert m.angles.theta[0] == pytest.approx(math.radians(30.0))
    # 1209.68 samples per revolution: revolution k holds the samples j with 1209.68 k <= j < 1209.68 (k + 1),
    # j = 0..1209 and 1210..2419 (the last sample, 2419 < 2419.35, is still in revolution 1)
    assert np.bincount(m.angles.revolution).tolist() == [1210, 1210]
    # every truth impact found in both revolutions, each within 0.5 deg
    assert len(m.detected) == 14 and np.nanmax(np.abs(m.difference_deg)) < 0.5
    assert sorted(np.round(m.nearest_deg, 3)) == sorted(SAMPLE_TRUTH_IMPACTS * 2)


# ---------------------------------------------------------------- fit.json
def _fake_fit(tmp_path, params):
    """A fit.json with the layout of xh-fit's (estimates, derived, parameters, dataset, settings)."""
    doc = {"converged": True, "exit_code": 0,
           "estimates": {"subsidence": {"value": 2.2e-4, "stderr": 1e-6, "ci95": [2.18e-4, 2.22e-4], "unit": "m",
                                        "kind": "model"},
                         "reciprocating_mass": {"value": 70.0, "stderr": 0.1, "ci95": [69.8, 70.2], "unit": "kg",
                                                "kind": "model"},
                         "rod_bending_stiffness": {"value": 6.0e4, "stderr": 100.0, "ci95": [5.98e4, 6.02e4],
                                                   "unit": "N m^2", "kind": "derived"},
                         "phase": {"value": 0.5, "stderr": 1e-4, "ci95": [0.4998, 0.5002], "unit": "rad",
                                   "kind": "nuisance"}},
           "derived": {"crosshead_mass": {"value": 70.0, "unit": "kg", "note": "tied to reciprocating_mass"}},
           "parameters": params.to_dict(),
           "dataset": {"t_start_s": 0.0, "window": {"t_start_s": 0.05}},
           "settings": {"simulation": {"rod_modes": 2, "rtol": 1e-7}}}
    p = tmp_path / "fit.json"
    p.write_text(json.dumps(doc))
    return p


def test_fit_file_gives_the_fitted_parameter_set(tmp_path, default_params):
    from xh_dae.reports.fit_file import load_fit_file

    f = load_fit_file(_fake_fit(tmp_path, default_params), {"restitution": 0.6})
    p = f.params
    assert p["subsidence"] == 2.2e-4 and p["reciprocating_mass"] == 70.0 and p["crosshead_mass"] == 70.0
    d = p["rod_diameter"]
    assert p["rod_youngs_modulus"] == pytest.approx(6.0e4 / (math.pi * d ** 4 / 64), rel=1e-12)
    assert p["restitution"] == 0.6
    assert f.phase == 0.5 and f.t_start == 0.05 and f.simulation["rod_modes"] == 2


# ---------------------------------------------------------------- the command
def _run(argv):
    return report_main(["monitor", *map(str, argv)])


@pytest.fixture(scope="module")
def synth_record(tmp_path_factory):
    """An xh-synth record (default machine, d = 0.24 mm, 2 revolutions, 5 % noise) with pressure columns."""
    from xh_dae.cli.synth import main as synth_main

    d = tmp_path_factory.mktemp("monitor")
    csv = d / "rec.csv"
    assert synth_main(["--set", "subsidence=2.4e-4", "--noise", "0.05", "--seed", "4", "--rate", "10000",
                       "--cycles", "2", "--warmup", "2", "--write-pressure", "--out", str(csv), "-q"]) == 0
    limits = d / "limits.csv"
    limits.write_text("segment,a_y3 limit [m/s^2]\n" + "".join(f"{k},100\n" for k in range(36)))
    return d, csv, limits


@pytest.fixture(scope="module")
def monitor_run(synth_record):
    d, csv, limits = synth_record
    out = d / "report"
    code = report_main(["monitor", str(csv), "--set", "subsidence=2.4e-4", "--segment-limits", str(limits),
                        "--out", str(out), "--dpi", "80", "-q"])
    return code, out


def test_monitor_detects_the_models_impacts_on_synth_data(monitor_run):
    code, out = monitor_run
    assert code == 0
    imp = pd.read_csv(out / "impacts.csv")
    summary = json.loads((out / "summary.json").read_text())
    landing = summary["dae"]["impact_angles_deg"]  # the jumps' impacts: the big pulses
    assert len(landing) == 4
    # every jump impact found in each of the 2 revolutions, and every detection within 0.5 deg of the model
    assert (imp["detected - model [deg]"].abs() < 0.5).all(), imp
    for r in range(2):
        got = imp[imp["revolution"] == r]["nearest model impact [deg]"].to_numpy()
        assert all(np.isclose(got, a).any() for a in landing)
    assert summary["detected_impacts"]["count"] == len(imp)


def test_monitor_files_read_back(monitor_run, default_params):
    from xh_dae.physics.rodload import rod_load_reversal

    code, out = monitor_run
    seg = pd.read_csv(out / "segments.csv")
    assert len(seg) == 3 * 36 and (seg["revolution"].astype(str).tail(36) == "all").all()
    assert {"a_y3 peak [m/s^2]", "a_y3 rms [m/s^2]", "a3 peak [m/s^2]", "a_y3 limit [m/s^2]",
            "a_y3 exceeded"} <= set(seg.columns)
    # exceedance marked where the peak is above the 100 m/s^2 limit, nowhere else
    np.testing.assert_array_equal(seg["a_y3 exceeded"], seg["a_y3 peak [m/s^2]"] > 100)
    assert seg["a_y3 exceeded"].any()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pressure_source"].startswith("measured")
    # the record's pressures are the model's polytropic cycle: the same reversal within the grid's resolution
    ref = rod_load_reversal(default_params.updated(subsidence=2.4e-4))
    assert summary["rod_load_reversal"]["reversal_deg"] == pytest.approx(ref.reversal_deg, abs=0.2)
    mean = pd.read_csv(out / "revolution_mean.csv")
    assert {"crank angle [deg]", "mean a_y3 [m/s^2]", "p_head [Pa]", "F_x [N]"} <= set(mean.columns)
    assert pd.read_csv(out / "model_events.csv")["event"].str.contains("DAE impact").sum() >= 4
    page = (out / "index.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "http://" not in page and "https://" not in page
    from matplotlib.image import imread

    for name in ("overview.png", "impact_zooms.png", "segments.png"):
        assert imread(out / name).shape[1] > 500
    assert load_parameter_set(str(out / "params.toml"))["subsidence"] == 2.4e-4


def test_monitor_page_in_headless_chromium(monitor_run, tmp_path):
    """The page renders in a real browser (a screenshot that is not blank)."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    code, out = monitor_run
    shot = tmp_path / "page.png"
    subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", f"--screenshot={shot}",
                    "--window-size=1400,2000", (out / "index.html").as_uri()], check=True, timeout=120,
                   capture_output=True)
    from matplotlib.image import imread

    img = imread(shot)
    assert img.shape[:2] == (2000, 1400)
    assert img[..., :3].std() > 0.05  # text and figures, not an empty page


@pytest.mark.parametrize("case", ["missing", "fit-not-json", "fit-and-params", "threshold", "limits", "short",
                                  "channel", "phase-with-crank-angle"])
def test_monitor_exit_codes(case, synth_record, tmp_path):
    d, csv, limits = synth_record
    out = tmp_path / "out"
    argv = [csv, "--out", out]
    expected = 3
    if case == "missing":
        argv[0] = tmp_path / "nope.csv"
    elif case == "fit-not-json":
        (tmp_path / "fit.json").write_text("{not json")
        argv += ["--fit", tmp_path / "fit.json"]
    elif case == "fit-and-params":
        argv += ["--fit", tmp_path / "fit.json", "--params", "hydrogen"]
        expected = 2
    elif case == "threshold":
        argv += ["--impact-threshold", "-1"]
        expected = 2
    elif case == "limits":
        bad = _limits_file(tmp_path, "segment,a_y3 limit [m/s^2]\n40,1\n")
        argv += ["--segment-limits", bad]
    elif case == "short":
        df = pd.read_csv(csv).head(500)
        argv[0] = tmp_path / "short.csv"
        df.to_csv(argv[0], index=False)
    elif case == "channel":
        argv += ["--impact-channel", "a_x9"]
        expected = 2
    elif case == "phase-with-crank-angle":  # the synth record has a crank-angle column
        argv += ["--phase", "30"]
        expected = 2
    assert _run(argv) == expected
    assert not out.exists()  # nothing half-written
