"""Simeon's flexible slider crank (Test Set for IVP Solvers) built with the mechanism builder.

Reference numbers (copied into xh_dae.validation.simeon):

* ``INITIAL`` / ``REFERENCE``: the test set's crank.f rev. 1.2 (2006) ``init()`` and reference
  solution at t = 0.1 s ("MEBDFI applied to slider crank problem, ATOL = RTOL = 1d-14", index 2;
  deTestSet ``cranksoln``, repo rforge/bvpsolve pkg/deTestSet/src/Ex_crank.f; the same init()
  in the C Radau5 and Python ports of crank.f).
* ``INITIAL_CRANKI`` / ``REFERENCE_CRANKI``: INIT and SOLN of the MEBDFI driver cranki.f (2000;
  repo fons/JavaOdeInt, the values of ../shared/benchmarks/README.md).

Why the index-2 formulation: the 9-digit initial positions violate the position constraint by
2.03e-10 m. The index-2 form imposes dg/dt = 0, so g keeps that value — and REFERENCE's
positions show exactly that residual at t = 0.1 s (test below), while REFERENCE_CRANKI's satisfy
g = 0 to 6e-17 (it is not the index-2 solution from its INIT). With g kept (no projection, no
Baumgarte term) our solution converges to REFERENCE as rtol shrinks; the projected start
converges to another solution, 5.7 digits from it — the 2e-10 m excites the undamped 2-4 kHz
longitudinal modes of the rod.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from xh_dae.cli.validate import main as validate_main
from xh_dae.validation import simeon


@pytest.fixture(scope="module")
def dae():
    return simeon.simeon_mechanism().build()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("XH_DAE_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "xh-cache"))


@pytest.mark.parametrize("y0", [simeon.INITIAL, simeon.INITIAL_CRANKI], ids=["testset", "cranki"])
def test_initial_accelerations_and_multipliers_match_init(dae, y0):
    """The model's M, f, G at the published positions/velocities give the published accelerations
    and multipliers (both sets list them as consistent for linear stiffness, no damping)."""
    p = dae.parameter_vector(None, alpha=0.0)  # g'' = 0 (index-1 form, no Baumgarte)
    _, z0, _ = dae.consistent_initial_values(y0[:7], y0[7:14], p, project=False)
    ref = y0[14:]
    # large components to 1e-6 relative; all components to 1e-9 of the largest (round-off of
    # the 9-digit positions)
    for i in (1, 2, 8):  # phi2'', x3'', lambda_loop_x
        assert z0[i] == pytest.approx(ref[i], rel=1e-6)
    np.testing.assert_allclose(z0, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_published_values_and_the_index2_invariant(dae):
    """Position-constraint residuals of the published vectors (computed here from RESMBS's
    constraints): both initial sets 2.03e-10 m; REFERENCE carries it to t = 0.1 s (index 2 keeps
    g), REFERENCE_CRANKI does not. Velocity constraints: crank.f's init() satisfies them to
    1e-14, cranki.f's INIT only to ~1e-8."""
    p = dae.parameter_vector(None)

    def residuals(y, t):
        g, gd = dae.constraint_function(t, y[:7], y[7:14], p)
        return np.max(np.abs(np.asarray(g))), np.max(np.abs(np.asarray(gd)))

    g0, gd0 = residuals(simeon.INITIAL, 0.0)
    g0c, gd0c = residuals(simeon.INITIAL_CRANKI, 0.0)
    assert g0 == pytest.approx(2.03e-10, rel=0.01) and g0c == pytest.approx(g0, rel=1e-6)
    assert gd0 < 1e-13 and 1e-9 < gd0c < 1e-7
    g_ref, _ = residuals(simeon.REFERENCE, simeon.T_END)
    g_old, _ = residuals(simeon.REFERENCE_CRANKI, simeon.T_END)
    assert g_ref == pytest.approx(g0, rel=0.01)
    assert g_old < 1e-15


def test_scd_meets_the_target_against_the_test_set_reference(dae):
    """Default run (index 2, rtol 1e-14, atol rtol x magnitude). Measured: positions 9.93,
    velocities 7.45, accelerations 6.32, multipliers 9.57; the issue's target is 7 on positions
    and velocities."""
    res = simeon.run(dae=dae)
    y = np.asarray(res["y"])
    assert len(y) == 24 and res["t"] == pytest.approx(simeon.T_END)
    assert res["scd_positions"] >= 7.0
    assert res["scd_velocities"] >= 7.0
    assert res["scd_accelerations"] >= 6.0
    assert res["scd_multipliers"] >= 9.0
    assert y[0] == pytest.approx(15.0, rel=1e-12)  # phi1 = Omega t (driving constraint)
    assert res["g_end"] == pytest.approx(2.03e-10, rel=0.02)  # the index-2 invariant is kept
    # the two published references disagree (scd 5.4 / 3.1): the older one is not matched better
    other = res["scd_other_reference"]
    assert other["reference"] == "cranki" and other["positions"] < 6.0


def test_scd_converges_with_the_tolerance(dae):
    """Measured: rtol 1e-8 -> positions 5.2, velocities 3.0; 1e-10 -> 6.9, 4.5; 1e-12 -> 8.5,
    6.0: each group gains digits as rtol shrinks (about 0.8 per decade)."""
    rows = [simeon.run(rtol=r, dae=dae) for r in (1e-8, 1e-10, 1e-12)]
    for g in ("positions", "velocities", "accelerations", "multipliers"):
        v = [r[f"scd_{g}"] for r in rows]
        assert v[0] + 1.0 < v[1] and v[1] + 1.0 < v[2], (g, v)


def test_projected_start_against_the_older_reference(dae):
    """The builder's default (project onto g = 0, Baumgarte) from cranki.f's INIT against its SOLN
    (measured at rtol 1e-10: positions 5.84, velocities 3.89, multipliers 5.52)."""
    res = simeon.run(rtol=1e-10, atol=None, dae=dae, formulation="projected", reference="cranki",
                     initial="cranki")
    assert res["scd_positions"] >= 5.5 and res["scd_velocities"] >= 3.5 and res["scd_multipliers"] >= 5.0
    assert res["drift"] < 1e-10
    rigid = [1, 2, 8, 9]  # phi2, x3 and their velocities: >= 7 digits
    assert simeon.scd(np.asarray(res["y"])[rigid], simeon.REFERENCE_CRANKI[rigid]) >= 7.0


def test_scd_definition_mixed_uses_absolute_error_for_zero_reference():
    ref = np.array([2.0, 0.0])
    assert simeon.scd([2.0002, 1e-5], ref) == pytest.approx(4.0)       # max(1e-4, 1e-5)
    assert simeon.scd([2.0, 1e-3], ref) == pytest.approx(3.0)          # absolute where ref = 0
    assert simeon.scd([2.0, 1e-3], ref, mixed=False) == float("inf")  # zero reference skipped


def test_cli_json_prints_one_object_and_exit_code_follows_quality_check(capsys):
    code = validate_main(["simeon", "--json", "-q"])
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    res = json.loads(out)
    assert code == 0 and res["quality_check"]["passed"]
    assert len(res["y"]) == 24 and res["t"] == pytest.approx(0.1)
    assert {"scd", "scd_positions", "scd_velocities", "scd_accelerations", "scd_multipliers",
            "wall_s", "reference_source"} <= set(res)
    # a loose tolerance misses 7 digits: exit 1
    assert validate_main(["simeon", "--json", "--rtol", "1e-8", "-q"]) == 1
    assert not json.loads(capsys.readouterr().out)["quality_check"]["passed"]


def test_cli_table(capsys):
    code = validate_main(["simeon", "--rtol", "1e-7", "--min-scd", "2", "--reference", "cranki",
                          "--formulation", "projected", "-q"])
    out = capsys.readouterr().out
    assert code == 0
    assert "scd positions" in out and "y24" in out and "quality check" in out and "reference cranki" in out


def test_cli_rejects_bad_tolerance(capsys):
    assert validate_main(["simeon", "--rtol", "-1", "-q"]) == 2
    assert "tolerances must be positive" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse: usage error, exit code 2
        validate_main(["simeon", "--formulation", "index3", "-q"])
    assert exc.value.code == 2 and "invalid choice: 'index3'" in capsys.readouterr().err


@pytest.mark.slow
def test_interpreted_equals_compiled(dae):
    """The interpreted and compiled DAE code give the same solution (same IDAS steps)."""
    res_c = simeon.run(dae=dae, compiled="auto")
    res_i = simeon.run(dae=dae, compiled=False)
    assert res_c["steps"] == res_i["steps"]
    np.testing.assert_allclose(res_c["y"], res_i["y"], rtol=1e-9, atol=1e-14)
