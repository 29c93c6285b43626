"""Parameter estimation (:mod:`xh_dae.estimation`): recovery, uncertainty, identifiability, failures.

The fits run on synthetic data from :func:`xh_dae.estimation.synthesize` (the DAE at rtol 1e-10
after three warm-up revolutions; the fit simulates at rtol 1e-8 after one), one revolution at
10 kHz to keep the default test run short — a coarser setting than the recovery study
(``estimation/``: two revolutions), which is why the tolerances here are stated per test.

Reference values and where they come from:

* truths (d = 0.26 mm, 78 kg, E = 1.7e11 Pa) are picked inside the default set's bounds
  (data/params/default.toml ``[bounds]``) and far from its values (0.1 mm, 60 kg, 2.06e11 Pa),
  which are the fit's initial guess;
* E·I = E π D⁴/64 with D = 0.05 m (default set), I = 3.0679616e-7 m⁴;
* the 95 % intervals must contain the truth — a fixed seed, so deterministic; the statistics of
  coverage are the recovery study's (reports/estimation).
"""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from xh_dae.errors import SolverError
from xh_dae.estimation import (
    OptimiserOptions,
    ParameterVector,
    Problem,
    Simulator,
    fit,
    load_dataset,
    noise_level,
    synthesize,
)
from xh_dae.estimation.initialise import InitOptions
from xh_dae.estimation.problem import FAILED_RESIDUAL
from xh_dae.estimation.simulate import fold
from xh_dae.parameters import load_parameter_set

PERIOD = 60.0 / 496.0
INERTIA = math.pi * 0.05 ** 4 / 64  # rod_diameter 0.05 m (default set)
TRUTH = {"subsidence": 2.6e-4, "reciprocating_mass": 78.0, "rod_youngs_modulus": 1.7e11}


@pytest.fixture(scope="module")
def params():
    return load_parameter_set("default")


@pytest.fixture(scope="module")
def truth_set(params):
    return params.updated(TRUTH)


@pytest.fixture(scope="module")
def data(truth_set):
    table, truth = synthesize(truth_set, noise=0.02, seed=3, cycles=1, crank_angle=True)
    return load_dataset(table, period=PERIOD), truth


def _truth_values():
    return {"subsidence": TRUTH["subsidence"], "reciprocating_mass": TRUTH["reciprocating_mass"],
            "rod_bending_stiffness": TRUTH["rod_youngs_modulus"] * INERTIA}


# ---------------------------------------------------------------------- recovery
@pytest.fixture(scope="module")
def recovered(params, data):
    ds, _ = data
    return fit(ds, params)


def test_initial_guess_is_far_from_the_truth(params):
    """Far in the sense of the cost: the raw cost's basin is about ±3 µm in d and ±1 kg in mass
    (initialise module doc); the guess is 160 µm and 18 kg away."""
    t = _truth_values()
    assert abs(params["subsidence"] - t["subsidence"]) / t["subsidence"] > 0.5
    assert abs(params["reciprocating_mass"] - t["reciprocating_mass"]) / t["reciprocating_mass"] > 0.2
    ei0 = params["rod_youngs_modulus"] * INERTIA
    assert abs(ei0 - t["rod_bending_stiffness"]) / t["rod_bending_stiffness"] > 0.15


def test_recovery_from_far_initial_guess(recovered):
    r = recovered
    t = _truth_values()
    assert r.converged and r.identifiable and r.ok
    assert r.cost < 1e-2 * r.initial_cost  # cost decreased (by orders of magnitude)
    assert r.value("subsidence") == pytest.approx(t["subsidence"], rel=0.01)
    assert r.value("reciprocating_mass") == pytest.approx(t["reciprocating_mass"], rel=0.01)
    assert r.value("rod_bending_stiffness") == pytest.approx(t["rod_bending_stiffness"], rel=0.02)
    for name, true in t.items():
        lo, hi = r.estimates[name].ci95
        assert lo <= true <= hi, f"{name}: 95 % interval [{lo:.6g}, {hi:.6g}] misses {true:.6g}"
        assert r.estimates[name].stderr > 0
    assert 0.8 < r.chi2_reduced < 1.2  # the residual is noise: the model explains the data


def test_result_reports_everything_the_issue_asks(recovered):
    d = json.loads(json.dumps(recovered.to_dict()))  # JSON-serialisable
    targets = {"subsidence", "reciprocating_mass", "rod_bending_stiffness"}
    # the default nuisance parameters beside the targets: contact, the crosshead's vertical mass,
    # and a sensor bias and gain per channel
    model_nuisance = {"restitution", "guide_clearance", "contact_stiffness", "crosshead_mass"}
    nuisance = model_nuisance | {f"{k}:{c}" for k in ("bias", "gain") for c in ("a_y3 [m/s^2]", "a3 [m/s^2]")}
    assert set(d["estimates"]) == targets | nuisance
    assert {k for k, e in d["estimates"].items() if e["kind"] != "nuisance"} == targets | model_nuisance
    for e in d["estimates"].values():
        assert {"value", "stderr", "ci95"} <= set(e) and len(e["ci95"]) == 2
    assert d["derived"]["rod_youngs_modulus"]["value"] == pytest.approx(
        d["estimates"]["rod_bending_stiffness"]["value"] / INERTIA)
    corr = np.array(d["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(corr), 1.0)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    ident = d["identifiability"]
    assert len(ident["singular_values"]) == len(targets | nuisance) and ident["messages"]
    assert d["cost_decreased"] and d["evaluations"]["simulations"] > 0 and "wall_time_s" in d
    assert set(d["residual_rms_m_s2"]) == {"a_y3 [m/s^2]", "a3 [m/s^2]"}
    text = str(recovered)
    assert "95 % interval" in text and "identifiability" in text and "rod_bending_stiffness" in text


def test_fitted_channels_match_a_fresh_simulation(recovered, params):
    """Guards against a bookkeeping error in the folding of samples onto one revolution."""
    v = {k: recovered.value(k) for k in ("subsidence", "reciprocating_mass", "rod_bending_stiffness",
                                         "restitution", "guide_clearance", "contact_stiffness",
                                         "crosshead_mass")}
    pset = params.updated(subsidence=v["subsidence"], reciprocating_mass=v["reciprocating_mass"],
                          rod_youngs_modulus=v["rod_bending_stiffness"] / INERTIA,
                          restitution=v["restitution"], guide_clearance=v["guide_clearance"],
                          contact_stiffness=v["contact_stiffness"], crosshead_mass=v["crosshead_mass"])
    theta = recovered.angles_rad
    t = np.mod(theta, 2 * math.pi) / (2 * math.pi / PERIOD)
    order = np.argsort(t)
    warm = recovered.settings["periodicity"]["warmup_revolutions"]
    out = Simulator(params, warmup=warm).simulate(pset, t[order], ["a_y3 [m/s^2]"]).channels["a_y3 [m/s^2]"]
    gain, bias = recovered.value("gain:a_y3 [m/s^2]"), recovered.value("bias:a_y3 [m/s^2]")
    np.testing.assert_allclose(recovered.fitted["a_y3 [m/s^2]"][order], gain * out + bias, atol=1e-9)


# ---------------------------------------------------------------------- identifiability
def test_rod_stiffness_from_the_horizontal_channel_alone_is_flagged(truth_set):
    """a3 is nearly kinematic: at 30 % noise its E·I interval is wider than the bounds — flagged;
    the vertical channel at the same relative noise pins E·I (checked below). Started at the truth
    without the initialisation: the question is the curvature at the optimum, not the search. The
    model nuisances (contact, crosshead mass) are held at the truth's values: the question is
    whether a3 carries E·I. With them fitted the verdict depends on which: with the crosshead mass
    fitted the a3 fit moves to a point whose E·I interval lies inside the bounds, with the contact
    stiffness fitted (a direction these data hardly constrain) the optimiser runs out of
    evaluations — both measured with the CLI, test_estimation_cli.test_unidentifiable_fit_exits_1."""
    opts = OptimiserOptions(init=InitOptions(enabled=False))
    verdicts = {}
    for ch in ("a3", "a_y3"):
        table, _ = synthesize(truth_set, noise=0.3, seed=3, cycles=1, crank_angle=True, channels=[ch])
        r = fit(load_dataset(table, period=PERIOD), truth_set, options=opts, contact=())
        verdicts[ch] = r
    a3 = verdicts["a3"]
    assert not a3.identifiable and not a3.ok
    assert "rod_bending_stiffness" in a3.identifiability["ci_wider_than_bounds"]
    assert any("rod_bending_stiffness is not identifiable" in m for m in a3.identifiability["messages"])
    assert verdicts["a_y3"].identifiable
    e = verdicts["a_y3"].estimates["rod_bending_stiffness"]
    assert (e.ci95[1] - e.ci95[0]) / e.value < 0.05


# ---------------------------------------------------------------------- failures
def test_failed_simulation_is_a_large_residual_and_a_log_line(params, data, caplog):
    ds, _ = data
    pv = ParameterVector(params, ["subsidence"], bounds={"subsidence": (0.0, 0.6)})
    prob = Problem(ds, pv, Simulator(params))
    # d = 0.6 m > l - r = 0.48 m: the mechanism locks, the parameter set is rejected
    with caplog.at_level(logging.WARNING, logger="xh_dae"):
        r = prob.residual(np.array([1.0]))
    assert np.all(r == FAILED_RESIDUAL) and prob.counters.failures == 1
    assert "simulation failed" in caplog.text and "locked mechanism" in caplog.text


def test_solver_failure_inside_a_fit_does_not_crash_it(params, data, monkeypatch, caplog):
    ds, _ = data
    pv = ParameterVector(params, ["subsidence"])
    sim = Simulator(params)
    real = sim.simulate
    calls = {"n": 0}

    def flaky(pset, times, channels, rates=False):
        calls["n"] += 1
        if calls["n"] % 3 == 2:
            raise SolverError("IDAS failed (IDA_CONV_FAIL)", "test", time=0.01)
        return real(pset, times, channels, rates)

    monkeypatch.setattr(sim, "simulate", flaky)
    prob = Problem(ds, pv, sim)
    opts = OptimiserOptions(init=InitOptions(enabled=False), max_evaluations=6)
    with caplog.at_level(logging.WARNING, logger="xh_dae"):
        from xh_dae.estimation.optimiser import Optimiser

        res = Optimiser(opts).run(prob)
    assert prob.counters.failures >= 1 and "IDA_CONV_FAIL" in caplog.text
    assert np.isfinite(res.cost) and res.cost <= res.initial_cost  # the best point is not a failed one


# ---------------------------------------------------------------------- building blocks
def test_noise_level_estimator():
    """White noise of known σ on a smooth signal with a few spikes: within 5 % (2 420 samples)."""
    rng = np.random.default_rng(1)
    t = np.arange(2420) / 1e4
    s = 200 * np.sin(2 * math.pi * 8.27 * t)
    s[[300, 900, 1500]] += 300.0
    est = noise_level(s + 1.3 * rng.standard_normal(t.size))
    assert est == pytest.approx(1.3, rel=0.05)


def test_parameter_vector_scaling_ties_and_derived_stiffness(params):
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"], phase=True)
    assert pv.names[-1] == "phase" and pv.tie_crosshead
    assert not pv.items[0].log and pv.items[1].log and pv.items[2].log  # d has lower bound 0
    u = np.array([0.3, 0.6, 0.2, 1.5])
    back = pv.to_u(pv.values(u))
    np.testing.assert_allclose(back, u, atol=1e-12)
    m = pv.values(u)["reciprocating_mass"]
    assert m == pytest.approx(20.0 * (200.0 / 20.0) ** 0.6)  # log scale over [20, 200] kg
    over = pv.model_overrides(pv.values(u))
    assert over["crosshead_mass"] == over["reciprocating_mass"]
    assert over["rod_youngs_modulus"] == pytest.approx(pv.values(u)["rod_bending_stiffness"] / INERTIA)
    # dx/du against a central difference
    h = 1e-6
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        fd = (pv.values(u + e)[pv.names[i]] - pv.values(u - e)[pv.names[i]]) / (2 * h)
        assert pv.dx_du(u)[i] == pytest.approx(fd, rel=1e-6)


def test_fold_maps_samples_onto_one_revolution():
    omega = 2 * math.pi / PERIOD
    theta = np.array([0.1, 2 * math.pi + 0.1, 4.0, 6.2, 2 * math.pi + 6.2])
    grid, inv = fold(theta, omega)
    assert np.all(np.diff(grid) > 0) and grid.size == 3
    np.testing.assert_allclose(grid[inv] * omega, np.mod(theta, 2 * math.pi), atol=1e-12)


def test_sensitivity_jacobian_matches_finite_differences(params, data):
    """IDAS forward sensitivities (chained through the crosshead-mass tie and E·I = E I) vs
    forward differences at the default step 1e-4: within 5 % per column (measured 1.5-2.8 %, the
    differences' own truncation and integration error; problem module doc)."""
    ds, _ = data
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    u = pv.to_u(_truth_values())
    jf = Problem(ds, pv, Simulator(params), jacobian="fd").jacobian(u)
    sens = Problem(ds, pv, Simulator(params), jacobian="sensitivities")
    js = sens.jacobian(u)
    for j in range(3):
        assert np.linalg.norm(js[:, j] - jf[:, j]) / np.linalg.norm(js[:, j]) < 5e-2
    # asked again at the same point (the polish, then the covariance): the kept one, no new solve
    again = sens.jacobian(u)
    assert np.array_equal(again, js) and sens.counters.sensitivity_solves == 1
    again[0, 0] += 1.0  # a copy: the kept Jacobian is not the caller's to change
    assert np.array_equal(sens.jacobian(u), js)
    sens.set_rtol(2e-8)  # other settings: solved again
    sens.jacobian(u)
    assert sens.counters.sensitivity_solves == 2
    sens.forget()  # and after forget()
    sens.jacobian(u)
    assert sens.counters.sensitivity_solves == 3


def test_robust_loss_resists_outliers(params, truth_set):
    """A burst of 40 consecutive outliers (+30 noise standard deviations, e.g. a loose cable) in
    a_y3. Plain least squares survives it only by widening its intervals (its residual variance
    grows ~30x); soft_l1 (threshold 3 sigma, IRLS-weighted covariance with a MAD scale) keeps the
    precision of the clean record and stays within 4 standard errors of the truth. Started at
    the truth without the initialisation and with the model nuisances held (``contact=()``: the
    record is the fit's own model's; the loss, not the search, is under test). Also guards the
    model-error widening against counting the outliers: it must use the robust χ² (widened from the
    plain χ², the soft_l1 intervals were once 4 times too wide)."""
    table, truth = synthesize(truth_set, noise=0.02, seed=11, cycles=1, crank_angle=True)
    # accept_chi2 1e6: no valley walk (the outliers' misfit is not a wrong basin; the walk took
    # 80-95 s a fit and cannot change what is asserted, which the 4-standard-error check guards)
    opts = {loss: OptimiserOptions(loss=loss, init=InitOptions(enabled=False), accept_chi2=1e6)
            for loss in ("linear", "soft_l1")}
    clean = fit(load_dataset(table, period=PERIOD), truth_set, contact=(), options=opts["linear"])
    sigma = truth["noise_sigma_m_s2"]["a_y3 [m/s^2]"]
    table.loc[600:639, "a_y3 [m/s^2]"] += 30 * sigma
    ds = load_dataset(table, period=PERIOD)
    plain = fit(ds, truth_set, contact=(), options=opts["linear"])
    robust = fit(ds, truth_set, contact=(), options=opts["soft_l1"])
    t = _truth_values()
    for n in t:
        se0 = clean.estimates[n].stderr
        assert plain.estimates[n].stderr > 2 * se0
        assert robust.estimates[n].stderr < 1.3 * se0
        assert abs(robust.value(n) - t[n]) < 4 * robust.estimates[n].stderr


@pytest.mark.slow
def test_parallel_finite_differences_equal_serial_ones(params, data):
    """Dask workers (2 processes) compute the same forward-difference Jacobian as this process,
    to round-off: the same code, tolerances and grid on every worker (parallel.py's contract)."""
    ds, _ = data
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    u = pv.to_u(_truth_values())
    serial = Problem(ds, pv, Simulator(params)).jacobian(u)
    par = Problem(ds, pv, Simulator(params), workers=2)
    try:
        parallel = par.jacobian(u)
    finally:
        par.close()
    np.testing.assert_allclose(parallel, serial, rtol=1e-9, atol=1e-9)


def test_local_fits_and_scan_simulations_on_workers_equal_serial_ones(params, data):
    """Capped local fits on a replica of the problem on Dask workers end where the same fits end
    in this process, to the bit, and count their simulations here; the initialiser's simulations
    on the workers equal its serial ones (the same code on the same input: local.py's contract)."""
    from xh_dae.estimation.initialise import Initialiser
    from xh_dae.estimation.local import LocalSettings, local_fit, local_fits

    ds, _ = data
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    settings = LocalSettings.of(OptimiserOptions(max_evaluations=3))
    starts = [pv.u0(), np.clip(pv.u0() + 0.05, 0.0, 1.0)]
    serial = Problem(ds, pv, Simulator(params))
    ref = [local_fit(serial, u, settings, staged=True, max_evaluations=2) for u in starts]
    par = Problem(ds, pv, Simulator(params), workers=2)
    try:
        got = local_fits(par, settings, [(u, True, 2) for u in starts])
        assert par.counters.remote_simulations == par.counters.simulations > 0
        for a, b in zip(ref, got):
            assert np.array_equal(a.x, b.x) and a.nfev == b.nfev
            assert par.cost(b.x) == serial.cost(a.x)  # the end point is cached here: no new simulation
        assert par.counters.remote_simulations == par.counters.simulations
        pts = [np.clip(pv.u0() + dx, 0.0, 1.0) for dx in (0.0, 0.1, 0.2)]
        a = Initialiser(serial, InitOptions()).models(pts)
        ini = Initialiser(par, InitOptions())
        b = ini.models(pts)
        assert ini.simulations == 3
        for ma, mb in zip(a, b):
            for c in ma:
                assert np.array_equal(ma[c], mb[c])
    finally:
        par.close()


def test_a_cluster_that_cannot_start_leaves_the_work_to_this_process(params, data, caplog, monkeypatch):
    """If the Dask workers cannot be started, the Jacobian is the serial one (computed here), a
    warning says so, and the problem runs serially from then on."""
    ds, _ = data
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    u = pv.to_u(_truth_values())
    serial = Problem(ds, pv, Simulator(params)).jacobian(u)
    par = Problem(ds, pv, Simulator(params), workers=2)

    class Broken:
        def map(self, fn, items):
            raise RuntimeError("Nanny failed to start.")

        def close(self):
            pass
    monkeypatch.setattr(par, "runner", lambda: Broken())
    with caplog.at_level(logging.WARNING, logger="xh_dae.estimation.problem"):
        got = par.jacobian(u)
    assert np.array_equal(got, serial)
    assert not par.parallel and par.counters.remote_simulations == 0
    assert "could not run on 2 Dask workers (RuntimeError: Nanny failed to start.)" in caplog.text


def test_initialiser_models_on_workers_replay_the_serial_loop(params, data, monkeypatch):
    """The initialiser's batch of simulations made elsewhere must give what its serial loop gives:
    the same channels, simulation count and cache, also when the cache is full and a point that
    was cached at the start is evicted before its turn (then simulated again, as serially), and
    for repeated points (simulated once). The 'workers' here are this process (``on_workers`` maps
    the point function with ``call_point``, as a worker does), so only the bookkeeping is under test."""
    from xh_dae.estimation.initialise import Initialiser
    from xh_dae.parallel import call_point

    ds, _ = data
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    rng = np.random.default_rng(5)
    pts = [np.clip(pv.u0() + 0.1 * rng.standard_normal(len(pv)), 0.0, 1.0) for _ in range(3)]
    filler = [rng.uniform(size=len(pv)) for _ in range(64)]

    def prepared(parallel: bool):
        prob = Problem(ds, pv, Simulator(params))
        ini = Initialiser(prob, InitOptions())
        ini._cache[pts[2].tobytes()] = ini.model(pts[2])  # cached first: the oldest entry
        for f in filler:  # made-up channels, enough to fill the cache
            ini._cache[f.tobytes()] = {"filler": f}
        if parallel:
            monkeypatch.setattr(type(prob), "parallel", property(lambda self: True))
            monkeypatch.setattr(prob, "on_workers", lambda fn, items: [call_point(fn, it) for it in items])
        return ini

    batch = [pts[0], pts[1], pts[0], pts[2], filler[10]]
    serial = prepared(False)
    want = serial.models(batch)
    par = prepared(True)
    got = par.models(batch)
    assert par.simulations == serial.simulations == 1 + 3  # pts[2] again: evicted before its turn
    assert list(par._cache) == list(serial._cache)
    for a, b in zip(want, got):
        assert a.keys() == b.keys() and all(np.array_equal(a[c], b[c]) for c in a)


def test_workers_of_a_fit_round_their_linear_algebra_as_this_process(params, data):
    """The fit's workers keep this process's BLAS threads (PointRunner blas_threads='inherited'),
    so an SVD like the trust-region step's, of a tall Jacobian, has the same bits there as here
    (OpenBLAS rounds 20 000 x 13 differently with one thread and two: measured)."""
    import functools

    import scipy.linalg

    ds, _ = data
    pv = ParameterVector(params, ["subsidence"])
    par = Problem(ds, pv, Simulator(params), workers=2)
    J = np.random.default_rng(0).standard_normal((20_000, 13))
    svd = functools.partial(scipy.linalg.svd, full_matrices=False)
    try:
        there = par.runner().map(svd, [J, J])
    finally:
        par.close()
    here = svd(J)
    for pr in there:
        assert pr.ok and all(np.array_equal(a, b) for a, b in zip(here, pr.value))
