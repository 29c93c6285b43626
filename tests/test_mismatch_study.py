"""The mismatch study's harness (estimation/mismatch_study.py) without fitting.

* Case drawing: reproducible from the seeds, every class in both sets, at least 30 study and 10
  hold-out cases, the hold-out seeds distinct from the study's, magnitudes inside the config's
  ranges, every truth a valid parameter set.
* Report builder: the per-class statistics of a made-up cases.csv against the hand computation
  written next to each row below (d errors, interval coverage and half-widths, exit codes, m3/E·I
  within tolerance or flagged, wall times, simulations), the targets' met/missed, and
  ``--report-only`` rebuilding summary.md, summary.json and the figures from that file.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import load_study_script

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "estimation" / "mismatch.toml"


@pytest.fixture(scope="module")
def ms():
    return load_study_script("mismatch_study")


@pytest.fixture(scope="module")
def cfg():
    with open(CONFIG, "rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def cases(ms, cfg):
    return ms.draw_cases(cfg, "all")


def test_cases_are_reproducible(ms, cfg, cases):
    again = ms.draw_cases(cfg, "all")
    assert json.dumps(again, sort_keys=True) == json.dumps(cases, sort_keys=True)
    # one set alone is the same as that set within "all"
    assert json.dumps(ms.draw_cases(cfg, "holdout"), sort_keys=True) == \
        json.dumps([c for c in cases if c["set"] == "holdout"], sort_keys=True)


def test_case_counts_classes_and_seeds(ms, cases):
    study = [c for c in cases if c["set"] == "study"]
    hold = [c for c in cases if c["set"] == "holdout"]
    assert len(study) >= 30 and len(hold) >= 10
    for group in (study, hold):
        assert {c["class"] for c in group} == set(ms.CLASSES)
        assert [c["case"] for c in group] == list(range(len(group)))
    # round-robin: the first cases of a set are one of each class
    assert len({c["class"] for c in study[:len(ms.CLASSES)]}) == len(ms.CLASSES)
    seeds_s, seeds_h = {c["seed"] for c in study}, {c["seed"] for c in hold}
    assert len(seeds_s) == len(study) and len(seeds_h) == len(hold)
    assert not seeds_s & seeds_h


def test_case_magnitudes_follow_the_config(ms, cfg, cases):
    from xh_dae.parameters import load_parameter_set

    base = load_parameter_set("default")
    dr, pt = cfg["draw"], cfg["perturbations"]
    for c in cases:
        tr = c["truth"]
        assert dr["subsidence"][0] <= tr["subsidence"] <= dr["subsidence"][1]
        assert dr["reciprocating_mass"][0] <= tr["reciprocating_mass"] <= dr["reciprocating_mass"][1]
        assert dr["rod_youngs_modulus"][0] <= tr["rod_youngs_modulus"] <= dr["rod_youngs_modulus"][1]
        assert dr["noise"][0] <= c["noise"] <= dr["noise"][1]
        assert 0 <= c["phase"] < 2 * np.pi
        names = set(c["perturbations"])
        if c["class"] == "combined":
            assert pt["combined"]["choose"][0] <= len(names) <= pt["combined"]["choose"][1]
        else:
            assert names == (set() if c["class"] == "none" else {c["class"]})
        assert ("restitution" in tr) == ("contact" in names)
        if "contact" in names:
            assert tr["contact_law"] in pt["contact"]["laws"]
            assert pt["contact"]["restitution"][0] <= tr["restitution"] <= pt["contact"]["restitution"][1]
        if "contact_stiffness" in names:
            f = tr["contact_stiffness"] / base["contact_stiffness"]
            assert pt["contact_stiffness"]["factor"][0] <= f <= pt["contact_stiffness"]["factor"][1]
        if "guide_clearance" in names:
            f = tr["guide_clearance"] / base["guide_clearance"]
            assert pt["guide_clearance"]["factor"][0] <= f <= pt["guide_clearance"]["factor"][1]
        if "crosshead_mass" in names:
            f = tr["crosshead_mass"] / tr["reciprocating_mass"]
            assert pt["crosshead_mass"]["factor"][0] <= f <= pt["crosshead_mass"]["factor"][1]
        assert c["rod_modes"] in (pt["rod_modes"]["choices"] if "rod_modes" in names else [4])
        assert (c["sensor"] is not None) == ("sensor" in names)
        if c["sensor"]:
            s = c["sensor"]
            assert pt["sensor"]["cutoff_Hz"][0] <= s["cutoff_Hz"] <= pt["sensor"]["cutoff_Hz"][1]
            assert pt["sensor"]["rho"][0] <= s["rho"] <= pt["sensor"]["rho"][1]
            for ch in cfg["study"]["channels"]:
                assert pt["sensor"]["gain"][0] <= s["gain"][ch] <= pt["sensor"]["gain"][1]
                assert pt["sensor"]["bias"][0] <= abs(s["bias"][ch]) <= pt["sensor"]["bias"][1]
                assert len(set(s["harmonics"][ch]["orders"])) == pt["sensor"]["harmonics"]
        truth = base.updated(tr)  # a valid parameter set
        assert truth["subsidence"] == tr["subsidence"]
        if "crosshead_mass" not in names:
            assert truth["crosshead_mass"] == truth["reciprocating_mass"]


def test_d_is_stratified_within_each_class(ms, cfg, cases):
    lo, hi = cfg["draw"]["subsidence"]
    for set_name in ms.SETS:
        for cls in ms.CLASSES:
            d = sorted(c["truth"]["subsidence"] for c in cases if c["set"] == set_name and c["class"] == cls)
            strata = [int((x - lo) / (hi - lo) * len(d)) for x in d]
            assert strata == list(range(len(d)))


def test_weak_flags_and_fit_overrides(ms):
    ident = {"identifiable": True, "singular_ratio": 1e-3, "correlated_pairs": [
        {"pair": ["reciprocating_mass", "rod_bending_stiffness"], "correlation": 0.97}],
        "at_bound": [], "ci_wider_than_bounds": [], "no_effect": [],
        "weakest_combination": {"subsidence": 0.1, "reciprocating_mass": 0.7, "rod_bending_stiffness": 0.7},
        "messages": ["singular values ... subsidence ...",
                     "reciprocating_mass and rod_bending_stiffness are strongly correlated (rho = +0.970)"]}
    flags, msgs = ms.weak_flags(ident, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    assert flags == {"subsidence": False, "reciprocating_mass": True, "rod_bending_stiffness": True}
    assert msgs == [ident["messages"][1]]
    flags, _ = ms.weak_flags({"weakly_identified": ["subsidence"], "messages": []}, ["subsidence"])
    assert flags == {"subsidence": True}
    kw = ms.fit_kwargs({"bias": True, "options": {"ci": "profile", "init": {"scan": [9, 5]}}})
    assert kw["bias"] is True and kw["options"].ci == "profile" and kw["options"].init.scan == (9, 5)
    assert ms.fit_kwargs({}) == {}
    with pytest.raises(ValueError, match="not a field of OptimiserOptions"):
        ms.fit_kwargs({"options": {"no_such_option": 1}})


def _made_up_cases() -> pd.DataFrame:
    nan = float("nan")
    cols = ["set", "case", "class", "perturbation", "status", "error", "d_true [m]", "d_est [m]", "d_ci_lo [m]",
            "d_ci_hi [m]", "exit_code", "m3_true [kg]", "m3_est [kg]", "m3_flagged", "EI_true [N m^2]",
            "EI_est [N m^2]", "EI_flagged", "wall_s", "simulations", "interval_method", "chi2_reduced"]
    rows = [
        # contact: d off 5 %, covered, half-width 0.07 d, exit 0; m3 +3.3 %, E·I +20 %
        ["study", 0, "contact", "a", "ok", "", 1e-4, 1.05e-4, 0.98e-4, 1.12e-4, 0, 60, 62, False, 5e4, 6e4, False,
         10, 100, "linear", 1.0],
        # sensor: d off 2 %, covered, half-width 0.04 d, exit 0
        ["study", 1, "sensor", "b", "ok", "", 5e-4, 5.1e-4, 4.9e-4, 5.3e-4, 0, 60, 60, False, 5e4, 5e4, False,
         30, 50, "linear", 1.0],
        # contact: d off +25 % with exit 0 (the bad case), not covered, half-width 0.05 d; m3 +16.7 % unflagged
        # (miss), E·I +40 % flagged (counts as ok)
        ["study", 2, "contact", "c", "ok", "", 2e-4, 2.5e-4, 2.4e-4, 2.6e-4, 0, 60, 70, False, 5e4, 7e4, True,
         20, 200, "linear", 3.0],
        # sensor: d exact, covered, half-width 0.0833 d, exit 0
        ["study", 3, "sensor", "d", "ok", "", 6e-4, 6e-4, 5.5e-4, 6.5e-4, 0, 60, 60, False, 5e4, 5e4, False,
         50, 150, "linear", 1.0],
        # contact: d off -7.5 %, covered, half-width 0.175 d, exit 1; m3 +8.3 %, E·I exact
        ["study", 4, "contact", "e", "ok", "", 4e-4, 3.7e-4, 3.0e-4, 4.4e-4, 1, 60, 65, False, 5e4, 5e4, False,
         40, 300, "profile", 5.0],
        # contact: the fit raised: a miss everywhere, not in the wall times
        ["study", 5, "contact", "f", "fit error", "SolverError: boom", 3e-4, nan, nan, nan, 4, 60, nan, nan, 5e4,
         nan, nan, 5, nan, nan, nan],
        # hold-out: one good case (coverage 1/1 = 100 % is above the 98 % limit: a miss)
        ["holdout", 0, "contact", "g", "ok", "", 3e-4, 3.1e-4, 2.9e-4, 3.3e-4, 0, 60, 61, False, 5e4, 5.1e4,
         False, 25, 80, "linear", 1.0],
    ]
    return pd.DataFrame(rows, columns=cols)


def test_statistics_against_hand_computation(ms, cfg, tmp_path):
    from xh_dae.io import write_csv

    write_csv(tmp_path / "cases.csv", _made_up_cases())
    df = ms.read_cases(tmp_path / "cases.csv")  # through the CSV, as --report-only reads it
    st = ms.statistics(df, cfg)
    c = st["study"]["classes"]["contact"]
    assert (c["cases"], c["fitted"], c["failed"]) == (4, 3, 1)
    assert (c["d_within"], c["covered"], c["exit0"], c["exit0_d_off"]) == (2, 2, 2, 1)
    assert c["d_within_share"] == c["coverage"] == c["exit0_share"] == 0.5
    assert c["median_half_width_rel"] == pytest.approx(0.07)         # of 0.07, 0.05, 0.175
    assert (c["m3_ok"], c["EI_ok"]) == (2, 3)
    assert (c["median_wall_s"], c["max_wall_s"], c["median_simulations"]) == (20, 40, 200)
    s = st["study"]["classes"]["sensor"]
    assert (s["cases"], s["d_within"], s["covered"], s["exit0"], s["exit0_d_off"], s["m3_ok"], s["EI_ok"]) == \
        (2, 2, 2, 2, 0, 2, 2)
    assert s["median_half_width_rel"] == pytest.approx((0.04 + 0.05 / 0.6) / 2)
    assert (s["median_wall_s"], s["max_wall_s"], s["median_simulations"]) == (40, 50, 100)
    a = st["study"]["classes"]["all"]
    assert (a["cases"], a["d_within"], a["covered"], a["exit0"], a["exit0_d_off"], a["m3_ok"], a["EI_ok"]) == \
        (6, 4, 4, 4, 1, 4, 5)
    assert a["median_half_width_rel"] == pytest.approx(0.07)         # of 0.07, 0.04, 0.05, 0.0833, 0.175
    assert (a["median_wall_s"], a["max_wall_s"], a["median_simulations"]) == (30, 50, 150)
    assert list(st["study"]["classes"]) == ["contact", "sensor", "all"]
    assert st["study"]["interval_methods"] == {"linear": 4, "profile": 1}
    met = [t["met"] for t in st["study"]["targets"]]
    # d within, coverage, half-width, exit 0 & off, m3, E·I, median wall 30 <= 30, worst 50 <= 120
    assert met == [False, False, True, False, False, False, True, True]
    met_h = [t["met"] for t in st["holdout"]["targets"]]
    assert met_h == [True, False, True, True, True, True, True, True]


def test_report_only_rebuilds_the_report(ms, tmp_path):
    from xh_dae.io import write_csv

    write_csv(tmp_path / "cases.csv", _made_up_cases())
    assert ms.main(["--report-only", "--out", str(tmp_path), "--config", str(CONFIG)]) == 0
    md = (tmp_path / "summary.md").read_text()
    assert "| contact | 4 | 2/4 (50 %) | 2/4 (50 %) | 7.00 % | 2/4 | 1 | 2/4 | 3/4 | 20 / 40 | 200 | 1 |" in md
    assert "## Hold-out set" in md and "MISSED" in md
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["statistics"]["holdout"]["classes"]["all"]["cases"] == 1
    for name in ("d_estimates.png", "d_error_by_class.png", "wall_time.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_coverage_by_method_against_hand_computation(ms, cfg):
    # two fits with d's half-width 1 µm: one explains the data (χ² 0.98, no widening) and misses by
    # 1.5 half-widths; one at χ² 3 with 10 000 degrees of freedom misses by 2 half-widths, and at
    # κ = 0.03 its interval widens by F = sqrt(1 + 0.03² · 10 000 · 2/3) = sqrt(7) = 2.65 (closed form
    # of result.model_error_factor) and covers
    df = pd.DataFrame({"d_true [m]": [3e-4, 3e-4], "d_est [m]": [3e-4 + 1.5e-6, 3e-4 + 2e-6],
                       "d_ci_lo [m]": [3e-4 + 0.5e-6, 3e-4 + 1e-6], "d_ci_hi [m]": [3e-4 + 2.5e-6, 3e-4 + 3e-6],
                       "chi2_reduced": [0.98, 3.0], "dof": [10_000, 10_000], "model_error_factor": [1.0, 1.0]})
    cbm = ms.coverage_by_method(df, cfg, 0.03)
    assert cbm["sandwich"]["covered"] == 0 and cbm["sandwich+model-error"]["covered"] == 1
    assert cbm["sandwich"]["median_half_width_rel"] == pytest.approx(1e-6 / 3e-4)
    assert cbm["sandwich+model-error"]["median_half_width_rel"] == pytest.approx((1 + math.sqrt(7)) / 2 * 1e-6 / 3e-4)
    # an interval recorded with its widening is first divided by it
    df2 = df.assign(**{"d_ci_lo [m]": [3e-4 + 0.5e-6, 3e-4 + 2e-6 - math.sqrt(7) * 1e-6],
                       "d_ci_hi [m]": [3e-4 + 2.5e-6, 3e-4 + 2e-6 + math.sqrt(7) * 1e-6],
                       "model_error_factor": [1.0, math.sqrt(7)]})
    again = ms.coverage_by_method(df2, cfg, 0.03)
    for name in ("sandwich", "sandwich+model-error"):
        assert again[name]["covered"] == cbm[name]["covered"]
        assert again[name]["median_half_width_rel"] == pytest.approx(cbm[name]["median_half_width_rel"], rel=1e-9)


class _Stop(BaseException):
    """Stands for the kill of a run (Ctrl-C, a lost session) after some cases: not an Exception, so not a
    failed point."""


def test_a_stopped_run_resumes_without_refitting_its_finished_cases(ms, monkeypatch, tmp_path, capsys):
    # run_case replaced by a stand-in that returns the case's truth row as an exact fit, so the
    # harness (checkpoint, resume rules, final table) is tested without fitting
    fitted = []

    def fake_run_case(item, stop_after=None):
        c = item["case"]
        if stop_after is not None and len(fitted) == stop_after:
            raise _Stop
        fitted.append(c["case"])
        d = c["truth"]["subsidence"]
        m3, ei = c["truth"]["reciprocating_mass"], 5e4
        return {**ms.case_row(c), "status": "ok", "d_est [m]": d, "d_ci_lo [m]": 0.95 * d, "d_ci_hi [m]": 1.05 * d,
                "exit_code": 0, "wall_s": 1.0, "simulations": 10, "EI_true [N m^2]": ei, "m3_est [kg]": m3,
                "m3_flagged": False, "EI_est [N m^2]": ei, "EI_flagged": False, "interval_method": "linear",
                "chi2_reduced": 1.0}

    argv = ["--set", "holdout", "--cases", "4", "--workers", "0", "--out", str(tmp_path), "--config", str(CONFIG)]
    ckpt = tmp_path / "mismatch-holdout.ckpt"
    monkeypatch.setattr(ms, "run_case", lambda item: fake_run_case(item, stop_after=2))
    with pytest.raises(_Stop):
        ms.main(argv)
    assert fitted == [0, 1] and ckpt.exists() and not (tmp_path / "cases.csv").exists()
    # a plain rerun would discard the two finished fits: refused, exit 2, the fix named
    monkeypatch.setattr(ms, "run_case", fake_run_case)
    with pytest.raises(SystemExit) as e:
        ms.main(argv)
    assert e.value.code == 2
    assert "holds 2 completed point(s)" in capsys.readouterr().err
    assert ms.main([*argv, "--resume"]) == 0
    assert fitted == [0, 1, 2, 3]  # only the two unfinished cases were fitted
    df = ms.read_cases(tmp_path / "cases.csv")
    assert list(df["case"]) == [0, 1, 2, 3] and (df["status"] == "ok").all()
    assert not ckpt.exists()  # removed once the outputs are written
    run = json.loads((tmp_path / "summary.json").read_text())["run"]["runs"]["holdout"]
    assert run["cases_from_checkpoint"] == 2
