"""``xh-fit --batch``: a fleet of files fitted serially and on a 2-worker Dask cluster.

Reference values: the files are made by ``xh-synth`` in the test, so each file's truth is the
``--set`` values given; the serial batch is the reference of the parallel one (issue 5: the same
results as a serial run, to 1e-12). Tolerances are stated where used.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from xh_dae.cli.fit import main as fit_main
from xh_dae.cli.synth import main as synth_main
from xh_dae.cli.batch_files import find_files, folder_names

PNG = b"\x89PNG\r\n\x1a\n"
INERTIA = math.pi * 0.05 ** 4 / 64  # default rod_diameter 0.05 m
# The records come from the fit's own model, so its contact and crosshead-mass nuisances are held
# (xh-fit --contact fixed --crosshead-mass tied): the batch plumbing is under test here, the
# nuisances' effect is the mismatch study's; a fit takes ~1/3 of the default's time.
SAME_MODEL = ["--contact", "fixed", "--crosshead-mass", "tied"]
TRUTHS = {"good_a": {"subsidence": 1.5e-4, "reciprocating_mass": 64.0, "rod_youngs_modulus": 2.1e11},
          "good_b": {"subsidence": 3.0e-4, "reciprocating_mass": 58.0, "rod_youngs_modulus": 1.9e11}}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Two good synthetic records (one revolution at 2 % noise, key-phasor column kept so the
    fits are short) and two bad files: semicolon-separated and empty."""
    d = tmp_path_factory.mktemp("fleet")
    for seed, (name, truth) in enumerate(TRUTHS.items(), start=11):
        sets = [a for k, v in truth.items() for a in ("--set", f"{k}={v}")]
        assert synth_main(sets + ["--noise", "0.02", "--seed", str(seed), "--cycles", "1",
                                  "--out", str(d / f"{name}.csv"), "-q"]) == 0
    (d / "bad_delimiter.csv").write_text("time [s];a_y3 [m/s^2]\n0;1\n0.001;2\n")
    (d / "bad_empty.csv").write_text("")
    return d


def _fleet_csv(out):
    return pd.read_csv(out / "fleet.csv", keep_default_na=False, na_values=[""])


@pytest.fixture(scope="module")
def serial(fleet, tmp_path_factory):
    """The good files fitted serially in this process: the reference of the cluster run."""
    out = tmp_path_factory.mktemp("serial") / "out"
    code = fit_main(["--batch", str(fleet / "good_*.csv"), "--out", str(out), "--workers", "0", "-q", *SAME_MODEL])
    return code, out


def test_serial_batch_fits_every_good_file_and_exits_0(serial):
    code, out = serial
    summary = json.loads((out / "fleet.json").read_text())
    assert code == 0 and summary["all_ok"] and summary["counts"] == {"ok": 2} and summary["exit_code"] == 0
    df = _fleet_csv(out)
    assert list(df["status"]) == ["ok", "ok"]
    for c in ("subsidence [m]", "subsidence stderr [m]", "subsidence ci95 lo [m]", "subsidence ci95 hi [m]",
              "reciprocating_mass [kg]", "rod_bending_stiffness [N m^2]", "reduced chi2 [-]", "wall time [s]"):
        assert c in df.columns, c
    for _, row in df.iterrows():
        name = row["fit dir"]
        truth = TRUTHS[name]
        # each file's estimate within 4 standard errors of its truth (the interval statistics are
        # the recovery study's; three estimates per file, two files)
        for k, true in (("subsidence", truth["subsidence"]), ("reciprocating_mass", truth["reciprocating_mass"]),
                        ("rod_bending_stiffness", truth["rod_youngs_modulus"] * INERTIA)):
            unit = {"subsidence": "m", "reciprocating_mass": "kg", "rod_bending_stiffness": "N m^2"}[k]
            z = (row[f"{k} [{unit}]"] - true) / row[f"{k} stderr [{unit}]"]
            assert abs(z) < 4, f"{name} {k}: z = {z:.2f}"
            assert row[f"{k} ci95 lo [{unit}]"] < row[f"{k} [{unit}]"] < row[f"{k} ci95 hi [{unit}]"]
        fit = json.loads((out / name / "fit.json").read_text())
        assert fit["converged"] and fit["data_file"].endswith(f"{name}.csv")
        # fleet.csv holds 12 significant digits (xh_dae.io.write_csv), fit.json the full double
        assert fit["estimates"]["subsidence"]["value"] == pytest.approx(row["subsidence [m]"], rel=1e-11)
        assert (out / name / "fit.png").read_bytes()[:8] == PNG
    assert (out / "fleet.png").read_bytes()[:8] == PNG
    assert not list(out.rglob("*.part"))


def test_cluster_batch_equals_serial_and_bad_files_do_not_stop_it(fleet, serial, tmp_path, capsys):
    """Two Dask worker processes: the same rows as the serial batch; the bad files are rows with
    status 'bad data' and their error, the good ones are fitted; exit 1 (not every file ok)."""
    out = tmp_path / "cluster"
    code = fit_main(["--batch", str(fleet / "*.csv"), "--out", str(out), "--workers", "2", "--no-plots",
                     *SAME_MODEL])
    text = capsys.readouterr().out
    assert code == 1
    assert "2 ok, 2 bad data" in text and "2 worker(s) (local-cluster)" in text
    df = _fleet_csv(out)
    ref = json.loads((serial[1] / "fleet.json").read_text())["rows"]
    rows = json.loads((out / "fleet.json").read_text())["rows"]
    assert [r["file"] for r in rows] == sorted(r["file"] for r in rows)
    rows = [r for r in rows if r["status"] == "ok"]
    assert [r["file"] for r in rows] == [r["file"] for r in ref]
    assert [r["sha256"] for r in rows] == [r["sha256"] for r in ref]
    assert list(df["status"]) == ["bad data", "bad data", "ok", "ok"]
    bad = df[df["status"] == "bad data"]
    assert "wrong delimiter" in df.loc[0, "error"] and "bad_delimiter.csv" in df.loc[0, "error"]
    assert "empty" in df.loc[1, "error"].lower() and "bad_empty.csv" in df.loc[1, "error"]
    assert bad["subsidence [m]"].isna().all()
    # every estimate, standard error, interval end and chi^2 to 1e-12 (full doubles of fleet.json)
    for r, s in zip(rows, ref):
        assert r["estimates"].keys() == s["estimates"].keys()
        for k, e in r["estimates"].items():
            a = [e["value"], e["stderr"], *e["ci95"]]
            b = [s["estimates"][k]["value"], s["estimates"][k]["stderr"], *s["estimates"][k]["ci95"]]
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=f"{r['file']} {k}")
        assert r["chi2_reduced"] == pytest.approx(s["chi2_reduced"], rel=1e-12)


def test_batch_usage_and_data_errors(fleet, tmp_path, capsys):
    out = tmp_path / "o"
    assert fit_main(["--batch", str(tmp_path / "nothing_*.csv"), "--out", str(out)]) == 3
    assert "no file matches --batch" in capsys.readouterr().err
    assert fit_main([str(fleet / "good_a.csv"), "--batch", str(fleet / "*.csv"), "--out", str(out)]) == 2
    assert "not both" in capsys.readouterr().err
    assert fit_main([str(fleet / "good_a.csv"), "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)]) == 2
    assert "--scheduler applies to --batch only" in capsys.readouterr().err
    assert fit_main(["--out", str(out)]) == 2
    assert "no data file given" in capsys.readouterr().err
    assert not out.exists()
    # only bad files: every row failed, the fleet is still written, exit 1
    assert fit_main(["--batch", str(fleet / "bad_*.csv"), "--out", str(out), "--workers", "0", "-q"]) == 1
    assert list(_fleet_csv(out)["status"]) == ["bad data", "bad data"]
    # a second batch into the same directory would replace the fleet: refused without --force
    assert fit_main(["--batch", str(fleet / "bad_*.csv"), "--out", str(out), "--workers", "0", "-q"]) == 2
    assert "already holds a fleet" in capsys.readouterr().err
    assert fit_main(["--batch", str(fleet / "bad_*.csv"), "--out", str(out), "--workers", "0", "-q",
                     "--force"]) == 1


def test_file_discovery_and_folder_names(tmp_path):
    (tmp_path / "sub").mkdir()
    for p in ("b.csv", "a.csv", "sub/a.csv", "sub/c.txt"):
        (tmp_path / p).write_text("x")
    (tmp_path / "dir.csv").mkdir()  # a directory that matches is skipped
    found = find_files(str(tmp_path / "**" / "*.csv"), exclude=[tmp_path / "b.csv"])
    assert [p.relative_to(tmp_path).as_posix() for p in found] == ["a.csv", "sub/a.csv"]
    assert folder_names(found) == ["a", "a-2"]
    assert folder_names([tmp_path / "machine #7 (north).csv", tmp_path / ".csv"]) == ["machine_7_north", "csv"]


def test_batch_on_an_existing_cluster_via_scheduler_address(fleet, tmp_path, capsys):
    """--scheduler ADDRESS: the tasks run on that cluster (bad files only: the plumbing, not the fits)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "o"
        code = fit_main(["--batch", str(fleet / "bad_*.csv"), "--out", str(out), "--scheduler",
                         cluster.scheduler_address, "--json", "-q"])
        fleet_json = json.loads(capsys.readouterr().out)
    assert code == 1 and fleet_json["counts"] == {"bad data": 2}
    assert fleet_json["runner"]["scheduler"] == cluster.scheduler_address
    assert fit_main(["--batch", str(fleet / "bad_*.csv"), "--out", str(tmp_path / "p"), "--scheduler",
                     "tcp://127.0.0.1:9", "-q"]) == 2  # nothing listens there: a usage error
    assert "--scheduler" in capsys.readouterr().err


def test_a_stopped_batch_resumes_with_only_the_unfinished_files(fleet, tmp_path, capsys, monkeypatch):
    """The resume logic with a stand-in fit (the fits themselves are the tests above): a batch
    interrupted at its third file keeps its two finished fits in OUT/fleet.ckpt; a plain rerun is
    refused (exit 2, naming both flags); ``--resume`` fits only the other two files, writes all four
    rows and removes the checkpoint; another configuration is refused; ``--restart`` fits all."""
    from pathlib import Path

    import xh_dae.estimation.batch as batch

    calls, stop = [], {"at": 3}

    def stand_in(task):
        _, item = task
        calls.append(Path(item.path).name)
        if len(calls) == stop["at"]:
            raise KeyboardInterrupt  # the user's Ctrl-C (or a kill) during the third fit
        return {"row": batch._row(item, "bad data", "stand-in fit"), "summary": None, "png": None}

    monkeypatch.setattr(batch, "fit_file", stand_in)
    out = tmp_path / "fleet_out"
    cmd = ["--batch", str(fleet / "*.csv"), "--out", str(out), "--workers", "0", "-q", "--no-plots"]
    assert fit_main(cmd) == 130
    assert "interrupted" in capsys.readouterr().err
    assert (out / batch.CHECKPOINT).exists() and not (out / "fleet.csv").exists()
    first = calls[:2]
    # a plain rerun would discard the two fits: refused, nothing fitted
    calls.clear()
    assert fit_main(cmd) == 2
    err = capsys.readouterr().err
    assert "2 completed point(s)" in err and "--resume" in err and "--restart" in err and not calls
    # --resume: only the two other files, on another number of workers (not part of the context)
    stop["at"] = 0
    assert fit_main(cmd[:4] + ["--workers", "1", "-q", "--no-plots", "--resume"]) == 1
    assert sorted(calls) == sorted(set(p.name for p in fleet.glob("*.csv")) - set(first))
    rows = json.loads((out / "fleet.json").read_text())["rows"]
    assert [r["index"] for r in rows] == [0, 1, 2, 3] and all(r["error"] == "stand-in fit" for r in rows)
    assert len(_fleet_csv(out)) == 4 and not (out / batch.CHECKPOINT).exists()
    # a stopped batch of one configuration is not resumed with another
    calls.clear()
    stop["at"] = 2
    out2 = tmp_path / "fleet_out2"
    cmd2 = cmd[:3] + [str(out2)] + cmd[4:]
    assert fit_main(cmd2) == 130
    capsys.readouterr()
    stop["at"] = 0
    assert fit_main(cmd2 + ["--rtol", "1e-7", "--resume"]) == 2
    assert "written by another run" in capsys.readouterr().err
    calls.clear()
    assert fit_main(cmd2 + ["--restart"]) == 1
    assert len(calls) == 4 and not (out2 / batch.CHECKPOINT).exists()
    # the flags belong to a batch with an output directory
    assert fit_main([str(fleet / "good_a.csv"), "--resume"]) == 2
    assert "--resume applies to --batch with --out DIR" in capsys.readouterr().err
    assert fit_main(cmd2 + ["--resume", "--restart"]) == 2
    assert "exclude each other" in capsys.readouterr().err
