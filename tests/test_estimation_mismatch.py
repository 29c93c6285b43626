"""``xh-fit`` on data its own model with its default contact did not generate, and the exit codes.

The truth record is made by the DAE with restitution 0.7 — the fit's parameter set assumes
0.5 (data/params/default.toml) — two revolutions at 10 kHz, 5 % white noise, no crank-angle
column. Reference values: the truth is the values set here (d = 0.3 mm, m3 = 60 kg, E·I of
the default rod); the 10 % tolerance on d is issue 9's target per case.

Exit-code semantics (issue 9 §5): holding the contact at the wrong restitution
(``--contact fixed``) leaves a misfit no parameter can remove (reduced χ² ≫ 1.1); when no
neighbouring minimum along the rod-preload valley is lower (:mod:`xh_dae.estimation.valley`)
that is a model-adequacy warning and exit 0; a single fit of d alone, with no valley to walk
and no second start to confirm its minimum (``--no-init --fit subsidence``), cannot be told
from a wrong basin: exit 1.
"""

from __future__ import annotations

import json
import math

import pytest

from xh_dae.cli.fit import main as fit_main
from xh_dae.estimation import fit, load_dataset, synthesize
from xh_dae.parameters import load_parameter_set

D_TRUE = 3.0e-4


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    params = load_parameter_set("default")
    truth = params.updated({"subsidence": D_TRUE, "restitution": 0.7})
    table, _ = synthesize(truth, noise=0.05, seed=11, rate=10_000.0, cycles=2, phase=math.radians(40.0),
                          crank_angle=False)
    path = tmp_path_factory.mktemp("mismatch") / "restitution07.csv"
    table.to_csv(path, index=False)
    return path


def test_mismatched_restitution_is_absorbed_by_the_contact_nuisance(record):
    params = load_parameter_set("default")
    data = load_dataset(record, period=60.0 / params["speed_rpm"])
    result = fit(data, params)
    d = result.estimates["subsidence"]
    assert abs(d.value - D_TRUE) <= 0.10 * D_TRUE
    assert d.ci95[0] <= D_TRUE <= d.ci95[1]
    assert d.ci95_method.startswith("sandwich")  # "+model-error" when the reduced chi^2 is above 1
    assert result.ok
    assert result.estimates["restitution"].value == pytest.approx(0.7, abs=0.1)


def test_model_error_confirmed_along_the_valley_exits_0_with_an_adequacy_warning(record, tmp_path, capsys):
    out = tmp_path / "fixed"
    code = fit_main([str(record), "--contact", "fixed", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["chi2_reduced"] > 1.5  # the wrong restitution cannot be fitted away
    assert summary["minimum_confirmed"] and not summary["explains_data"]
    assert code == 0 and summary["exit_code"] == 0
    assert "model-adequacy warning" in captured.err
    fit_json = json.loads((out / "fit.json").read_text())
    walked = fit_json["settings"]["valley"]
    # the walk tried the neighbours of the minimum inside the bounds, and none ended lower
    assert walked["done"] and walked["held"] and len(walked["steps"]) >= 1
    assert all(s["cost"] >= walked["cost"] * (1 - 2e-3) for s in walked["steps"] if not s["lower"])
    adequacy = fit_json["model_adequacy"]
    assert adequacy["adequate"] is False and adequacy["channels"]["a_y3 [m/s^2]"]["rms_over_sigma"] > 1.2
    assert (out / "residuals.png").stat().st_size > 0


def test_unconfirmed_misfit_is_not_trusted_exit_1(record, tmp_path, capsys):
    # d alone (no rod-preload valley to walk) from one start: nothing can confirm the minimum
    code = fit_main([str(record), "--contact", "fixed", "--no-init", "--fit", "subsidence",
                     "--out", str(tmp_path / "f"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert not summary["minimum_confirmed"] and not summary["explains_data"]
    assert code == 1 and summary["exit_code"] == 1
