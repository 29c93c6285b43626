"""The recovery study's harness (estimation/recovery_study.py) without fitting: ``--noise``."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest
from conftest import load_study_script

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rs():
    return load_study_script("recovery_study")


def test_noise_level_not_in_the_config_is_a_usage_error(rs, tmp_path, capsys):
    """A level the config does not list has no noise seeds of its own: exit 2 naming the levels."""
    with pytest.raises(SystemExit) as exc:
        rs.main(["--noise", "0.07", "--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--noise 0.07 is not a noise level" in err and "0.05" in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_noise_selects_the_levels_and_keeps_their_seeds(rs, monkeypatch, tmp_path):
    """Only the chosen level's fits run, with the seeds they have in the full study (the seed of
    level i is the truth's noise seed + i, so a partial run repeats the full run's records)."""
    with open(ROOT / "estimation" / "config.toml", "rb") as fh:
        cfg = tomllib.load(fh)
    levels = [float(v) for v in cfg["study"]["noise_levels"]]
    seen = {}

    def fake_run_points(fn, items, workers=None, progress=None, checkpoint=None):
        seen["items"] = list(items)
        raise SystemExit(0)  # stop before fitting or writing

    import xh_dae.parallel

    monkeypatch.setattr(xh_dae.parallel, "run_points", fake_run_points)
    with pytest.raises(SystemExit):
        rs.main(["--noise", "0.05", "--truths", "3", "--out", str(tmp_path)])
    items = seen["items"]
    i = levels.index(0.05)
    base = {c["truth_id"]: c["noise_seed"] for c in rs.draw_truths({**cfg, "study": {**cfg["study"], "truths": 3}})}
    assert [it["noise"] for it in items] == [0.05] * 3
    assert [it["noise_seed"] for it in items] == [base[it["truth_id"]] + i for it in items]
    assert not any(tmp_path.iterdir())


def test_nuisances_none_reaches_the_fit(rs, monkeypatch, tmp_path):
    # --nuisances none is recorded in the config the items carry, and run_case hands it to fit()
    seen = {}

    def fake_run_points(fn, items, workers=None, progress=None, checkpoint=None):
        seen["items"] = list(items)
        raise SystemExit(0)

    import xh_dae.estimation
    import xh_dae.parallel

    monkeypatch.setattr(xh_dae.parallel, "run_points", fake_run_points)
    with pytest.raises(SystemExit):
        rs.main(["--noise", "0.05", "--truths", "1", "--nuisances", "none", "--out", str(tmp_path)])
    item = seen["items"][0]
    assert item["study"]["fit_options"] == {"bias": False, "gain": False, "contact": []}

    class Stop(Exception):
        pass

    def fake_fit(data, params, names, **kw):
        seen["kw"] = kw
        raise Stop

    monkeypatch.setattr(xh_dae.estimation, "fit", fake_fit)
    with pytest.raises(Stop):
        rs.run_case(item)
    assert seen["kw"]["bias"] is False and seen["kw"]["gain"] is False and seen["kw"]["contact"] == []


def test_report_states_the_run_as_it_was(rs, tmp_path):
    """The report's text takes the worker count and the run's options from the run's record: the
    committed no-nuisance hold-out ran on one worker with ``--nuisances none`` (its summary.json),
    so it must not say "two fits at a time" nor lose the option; rebuilt with ``--report-only``
    from copies of its files."""
    import json
    import shutil

    src = ROOT / "reports" / "estimation" / "holdout_no_nuisances"
    for name in ("recovery.csv", "summary.json"):
        shutil.copy(src / name, tmp_path / name)
    with open(src / "summary.json", encoding="utf-8") as fh:
        workers = json.load(fh)["run"]["workers"]
    assert workers == 1
    assert rs.main(["--report-only", "--config", str(ROOT / "estimation" / "holdout.toml"),
                    "--out", str(tmp_path)]) == 0
    text = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "1 fit(s) at a time" in text and "two fits at a time" not in text
    assert "on 1 Dask worker(s)" in text
    # the run's --nuisances none is in its summary.json's config, not in holdout.toml: kept
    assert "`--nuisances none`" in text
    with open(tmp_path / "summary.json", encoding="utf-8") as fh:
        assert json.load(fh)["config"]["study"]["fit_options"] == {"bias": False, "gain": False, "contact": []}


def test_refit_case_fits_the_study_item_of_that_truth(rs, monkeypatch, capsys):
    """``estimation/refit_case.py recovery N`` hands the study's own item (truth, noise seed, phase)
    to the study's ``run_case``, with the log level asked for; a truth outside the config exits 2."""
    refit = load_study_script("refit_case")
    with open(ROOT / "estimation" / "config.toml", "rb") as fh:
        cfg = tomllib.load(fh)
    expected = [it for it in rs.study_items(cfg) if it["truth_id"] == 3 and it["noise"] == 0.05]
    assert len(expected) == 1
    got = {}

    def fake_run_case(item):
        got.update(item)
        return {"truth_id": item["truth_id"]}

    monkeypatch.setattr(sys.modules["recovery_study"], "run_case", fake_run_case)
    assert refit.main(["recovery", "3", "--noise", "0.05", "--fit-option", "gain=false"]) == 0
    for k in ("truth", "phase", "noise", "noise_seed"):
        assert got[k] == expected[0][k]
    assert got["log_level"] == 20 and got["study"]["fit_options"]["gain"] is False
    with pytest.raises(SystemExit) as exc:
        refit.main(["recovery", str(cfg["study"]["truths"])])
    assert exc.value.code == 2 and "is not in the config's" in capsys.readouterr().err


def test_refit_case_refuses_options_of_the_other_study(capsys):
    """``--set`` belongs to the mismatch study and ``--noise`` to the recovery study: exit 2."""
    refit = load_study_script("refit_case")
    for argv, text in ((["recovery", "3", "--set", "holdout"], "--set applies to the mismatch study"),
                       (["mismatch", "3", "--noise", "0.05"], "--noise applies to the recovery study")):
        with pytest.raises(SystemExit) as exc:
            refit.main(argv)
        assert exc.value.code == 2 and text in capsys.readouterr().err


def test_refit_case_fits_the_mismatch_study_item_of_that_case(monkeypatch):
    """``refit_case.py mismatch N --set holdout`` hands the study's own item of case N (as
    ``mismatch_study.study_items`` makes it) to its ``run_case``, the ``--fit-option`` added."""
    refit = load_study_script("refit_case")
    ms = load_study_script("mismatch_study")
    with open(ROOT / "estimation" / "mismatch.toml", "rb") as fh:
        cfg = tomllib.load(fh)
    expected = [it for it in ms.study_items(cfg, ms.draw_cases(cfg, "holdout")) if it["case"]["case"] == 2]
    assert len(expected) == 1
    got = {}
    monkeypatch.setattr(ms, "run_case", lambda item: got.update(item) or {"case": item["case"]["case"]})
    assert refit.main(["mismatch", "2", "--set", "holdout", "--fit-option", "gain=false"]) == 0
    assert got["case"] == expected[0]["case"] and got["study"] == expected[0]["study"]
    assert got["fit"] == {**expected[0]["fit"], "gain": False} and got["log_level"] == 20
