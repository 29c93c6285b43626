"""``xh-synth`` and ``xh-fit`` end to end: files, JSON, exit codes, the shipped sample.

Reference values: the shipped sample's truth is its ``accel_default.truth.json`` (written by
``xh-synth`` with the command recorded in it and in data/samples/README.md); the synthetic files
here are made by ``xh-synth`` in the test itself, so their truth is the ``--set`` values given.
Tolerances are stated where used.
"""

from __future__ import annotations

import hashlib
import json
import math

import pandas as pd
import pytest

from xh_dae.cli.fit import main as fit_main
from xh_dae.cli.synth import main as synth_main
from xh_dae.parameters import data_dir

PNG = b"\x89PNG\r\n\x1a\n"
INERTIA = math.pi * 0.05 ** 4 / 64  # default rod_diameter 0.05 m


def test_synth_writes_csv_and_truth_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "a.csv"
    args = ["--set", "subsidence=3e-4", "--noise", "0.01", "--seed", "4", "--cycles", "1.5", "--phase", "45",
            "--bias", "a_y3=0.25", "--out", str(out), "--json"]
    assert synth_main(args) == 0
    info = json.loads(capsys.readouterr().out)
    df = pd.read_csv(out)
    assert list(df.columns) == ["time [s]", "crank angle [deg]", "a_y3 [m/s^2]", "a3 [m/s^2]"]
    assert len(df) == math.ceil(1.5 * 60 / 496 * 1e4)  # 1.5 revolutions at 10 kHz, 496 rpm
    assert df["crank angle [deg]"].iloc[0] == pytest.approx(45.0)
    truth = json.loads((tmp_path / "a.truth.json").read_text())
    assert truth["parameters"]["subsidence"] == 3e-4 and truth["phase_deg"] == pytest.approx(45.0)
    assert truth["bias_m_s2"]["a_y3 [m/s^2]"] == 0.25 and truth["seed"] == 4
    assert info["truth_path"].endswith("a.truth.json")
    assert synth_main(args) == 2  # exists: not overwritten without --force
    assert "already exists" in capsys.readouterr().err
    assert synth_main(args + ["--force", "--no-crank-angle"]) == 0
    assert "crank angle [deg]" not in pd.read_csv(out).columns


def test_synth_then_fit_with_unknown_phase_and_bias(tmp_path, capsys):
    """No key-phasor and a sensor bias: phase and bias are nuisance parameters of the fit.
    One revolution at 2 % noise (coarser than the study: short test run)."""
    data = tmp_path / "accel.csv"
    sets = ["--set", "subsidence=1.6e-4", "--set", "reciprocating_mass=66", "--set", "rod_youngs_modulus=2.2e11"]
    assert synth_main(sets + ["--noise", "0.02", "--seed", "7", "--cycles", "1", "--phase", "100",
                              "--bias", "a_y3=0.4", "--no-crank-angle", "--out", str(data), "-q"]) == 0
    capsys.readouterr()
    out = tmp_path / "fit"
    code = fit_main([str(data), "--bias", "--out", str(out), "--json", "-q"])
    summary = json.loads(capsys.readouterr().out)  # one JSON object on stdout
    assert code == 0 and summary["converged"] and summary["exit_code"] == 0
    est = summary["estimates"]
    for name in ("subsidence", "reciprocating_mass", "rod_bending_stiffness", "phase", "bias:a_y3 [m/s^2]"):
        assert {"value", "stderr", "ci95"} <= set(est[name])
    truth = {"subsidence": 1.6e-4, "reciprocating_mass": 66.0, "rod_bending_stiffness": 2.2e11 * INERTIA,
             "phase": math.radians(100.0), "bias:a_y3 [m/s^2]": 0.4}
    # five estimates at once: each within 4 standard errors (a 95 % interval would miss one of
    # five in a fifth of the seeds; the coverage statistics are the recovery study's)
    for name, true in truth.items():
        z = (est[name]["value"] - true) / est[name]["stderr"]
        assert abs(z) < 4, f"{name}: {est[name]['value']:.6g} +- {est[name]['stderr']:.2g} vs {true:.6g}"
    assert summary["derived"]["phase_deg"]["value"] == pytest.approx(100.0, abs=0.05)
    on_disk = json.loads((out / "fit.json").read_text())
    assert on_disk["data_sha256"] == hashlib.sha256(data.read_bytes()).hexdigest()
    cfg = on_disk["configuration"]
    assert cfg["bias"] and cfg["fit"] == ["subsidence", "reciprocating_mass", "rod_bending_stiffness"]
    assert on_disk["parameters"]["speed_rpm"] == 496.0 and "versions" in on_disk
    assert (out / "fit.png").read_bytes()[:8] == PNG
    assert not list(out.glob("*.part"))


def test_shipped_sample_fits_right_after_install(tmp_path, capsys):
    sample = data_dir() / "samples" / "accel_default.csv"
    truth = json.loads((data_dir() / "samples" / "accel_default.truth.json").read_text())
    out = tmp_path / "fit"
    assert fit_main([str(sample), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "converged, identifiable" in text and "95 % interval" in text and str(out) in text
    est = json.loads((out / "fit.json").read_text())["estimates"]
    for name in ("subsidence", "reciprocating_mass", "rod_bending_stiffness"):
        lo, hi = est[name]["ci95"]
        assert lo < est[name]["value"] < hi
        # one record: each 95 % interval misses with probability 5 % (three: ~14 %), so the truth is
        # checked at 3 standard errors (all three by chance: 0.8 %); coverage is the studies' measure
        # (the sample's E·I estimate sits 2.0 standard errors above its truth with the default method)
        assert abs(est[name]["value"] - truth["parameters"][name]) <= 3 * est[name]["stderr"]


@pytest.mark.parametrize("args, message", [
    (["--fit", "subsidense"], "did you mean 'subsidence'"),
    (["--fit", "contact_law"], "is a switch"),
    (["--bounds", "subsidence=1:0"], "LO must be smaller than HI"),
    (["--bounds", "speed_rpm=1:2"], "not fitted"),
    (["--fit", "speed_rpm"], "no bounds for the fitted parameter 'speed_rpm'"),
    (["--scan", "7by4"], "NLOADxNMASS"),
])
def test_fit_usage_errors_exit_2(tmp_path, capsys, args, message):
    sample = data_dir() / "samples" / "accel_default.csv"
    assert fit_main([str(sample), "--out", str(tmp_path / "o"), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_fit_channel_not_in_data_is_bad_data(tmp_path, capsys):
    df = pd.read_csv(data_dir() / "samples" / "accel_default.csv")[["time [s]", "a3 [m/s^2]"]]
    path = tmp_path / "x.csv"
    df.to_csv(path, index=False)
    assert fit_main([str(path), "--channels", "a_y3", "--out", str(tmp_path / "o")]) == 3
    assert "missing column(s) 'a_y3 [m/s^2]'" in capsys.readouterr().err


def test_unidentifiable_fit_exits_1(tmp_path, capsys):
    """Rod stiffness from the horizontal channel alone at 30 % noise (see test_estimation_fit):
    exit code 1 and the verdict in the JSON. The model nuisances are held (``--contact fixed
    --crosshead-mass tied``): the question is whether a3 carries E·I. Measured with them fitted: the
    crosshead mass fitted moves the fit to m3 67 kg, crosshead mass 44 kg and an E·I interval inside
    the bounds; the contact stiffness fitted, a direction these data hardly constrain, ends the fit at
    the evaluation limit (not converged, exit 1, E·I interval still wider than the bounds)."""
    data = tmp_path / "a3.csv"
    sets = ["--set", "subsidence=2.6e-4", "--set", "reciprocating_mass=78", "--set", "rod_youngs_modulus=1.7e11"]
    assert synth_main(sets + ["--channels", "a3", "--noise", "0.3", "--seed", "3", "--cycles", "1",
                              "--out", str(data), "-q"]) == 0
    capsys.readouterr()
    code = fit_main([str(data), *sets, "--no-init", "--contact", "fixed", "--crosshead-mass", "tied", "--out", str(tmp_path / "fit"),
                     "--json", "-q", "--no-plots"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and summary["converged"] and not summary["identifiable"]
    assert "rod_bending_stiffness" in summary["identifiability"]["ci_wider_than_bounds"]


def test_single_fit_workers_default_to_one_per_cpu_and_the_environment(monkeypatch, tmp_path, capsys):
    """``--workers`` wins, then ``$XH_DAE_WORKERS``, then one worker per CPU; a bad variable is a
    usage error (exit 2) that names it, before anything is written."""
    from xh_dae.cli.fit import single_fit_workers
    from xh_dae.parallel import default_workers

    monkeypatch.delenv("XH_DAE_WORKERS", raising=False)
    assert single_fit_workers(None) == default_workers()
    assert single_fit_workers(3) == 3
    monkeypatch.setenv("XH_DAE_WORKERS", "1")
    assert single_fit_workers(None) == 1 and single_fit_workers(0) == 0
    monkeypatch.setenv("XH_DAE_WORKERS", "two")
    sample = data_dir() / "samples" / "accel_default.csv"
    assert fit_main([str(sample), "--out", str(tmp_path / "o")]) == 2
    assert "$XH_DAE_WORKERS='two' is not a number of workers" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
