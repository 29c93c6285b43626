r"""``xh-fit`` speed: one revolution at 10 kHz, three parameters, from the default initial guess.

Issue 4. Synthetic data (``xh_dae.estimation.synthesize``): the default machine with
d = 0.2 mm, m3 = 70 kg, E = 1.8e11 Pa (E·I = 55 223 N m²), one revolution at 10 kHz, channels
a_y3 and a3 with a crank-angle column, 5 % noise. Fitted parameters: ``subsidence``,
``reciprocating_mass``, ``rod_bending_stiffness`` from the parameter set's values
(0.1 mm, 60 kg, 2.06e11 Pa), default options.

Measured:

1. **cold run** — ``python -m xh_dae.cli.fit`` in a fresh process with a fresh, empty
   ``XH_DAE_CACHE_DIR``: wall time of the whole process, including building the model and
   compiling its C code (simulation and sensitivity libraries);
2. **second invocation** — the same command again with the same cache directory: its wall time
   and the number of libraries it compiled (``compiling ...`` log lines of
   :mod:`xh_dae.solvers.compile`; must be 0) and reused (``reusing compiled ...``);
3. **warm fits** — ``--repeats`` fits in this process (compiled code loaded) on records with
   different noise seeds: median and all wall times, simulations, Jacobians;
4. **Jacobian cost** at the optimum, relative to one simulation (best of 3): forward
   differences (the iterations' Jacobian), the same on a 2-worker Dask cluster (and the
   cluster's start-up), and IDAS forward sensitivities (the covariance's), and their agreement.

   The same fits again on one Dask worker per CPU (``OptimiserOptions(workers=N)``, as
   ``xh-fit`` runs a single file; each fit starts its own cluster), and whether their estimates
   are identical to the serial fits'.
5. **mismatch fits** (issue 9 §6) — records a user would have: 3 revolutions at 20 kHz, no
   crank-angle column, 5 % noise, d = 0.3 mm, made by a model that is not the fit's
   (:data:`MISMATCH`: restitution 0.7, guide clearance +20 %, crosshead mass 0.8 × m3), each
   fitted with the default options in this process and then on one worker per CPU, one fit at a
   time: wall time, simulations (and how many ran on the workers), the cost in
   simulation-equivalents (wall time over one simulation of the same record, which does not
   depend on the machine's speed), and whether the parallel fit's estimates and intervals are
   identical to the serial fit's. On the first record, the cost of the phase column's rates
   (the time derivatives of the channels) in simulations: by the compiled Function from a run's
   states, as a fit computes them (at its Jacobians' points only), and by the interpreted one,
   as every evaluation computed them before.

The last line printed is one JSON object (``median_fit_s``, ``median_fit_mismatch_s``,
``max_fit_mismatch_s``, ``median_fit_mismatch_simulations`` and the rest). The machine is
shared: the load average is printed with the results.

Usage::

    python benchmarks/bench_fit.py [--repeats 5] [--keep DIR] [--no-mismatch]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TRUTH = {"subsidence": 2.0e-4, "reciprocating_mass": 70.0, "rod_youngs_modulus": 1.8e11}
#: truth models of the mismatch fits: what differs from the fit's default model (d = 0.3 mm)
MISMATCH = ({"restitution": 0.7}, {"guide_clearance": 2.4e-4}, {"crosshead_mass": 48.0})


def mismatch_fits(work: Path, params, workers) -> list[dict]:
    """Fit each :data:`MISMATCH` record once per entry of ``workers`` (module doc, item 5)."""
    from xh_dae.estimation import OptimiserOptions, ParameterVector, Problem, Simulator, fit, load_dataset, synthesize
    from xh_dae.io import write_csv

    rows = []
    for k, over in enumerate(MISMATCH):
        truth = params.updated({"subsidence": 3.0e-4, **over})
        table, _ = synthesize(truth, noise=0.05, seed=100 + k, rate=20_000.0, cycles=3,
                              phase=math.radians(25.0 * k + 10.0), crank_angle=False)
        path = work / f"mismatch{k}.csv"
        write_csv(path, table)
        data = load_dataset(path, period=60 / params["speed_rpm"])
        pv = ParameterVector(params, ["subsidence"], phase=True)
        one = Problem(data, pv, Simulator(params))
        one.residual(pv.u0())  # load the code
        t0 = time.perf_counter()
        for _ in range(3):
            one.forget()
            one.residual(pv.u0())
        sim_s = (time.perf_counter() - t0) / 3
        if k == 0:
            rates = rate_costs(truth, data)
            print(f"rates of the phase column (mismatch record, {rates['points']} times): compiled "
                  f"{rates['compiled_s']:.3f} s = {rates['compiled_in_simulations']:.2f} simulations, interpreted "
                  f"{rates['interpreted_s']:.3f} s = {rates['interpreted_in_simulations']:.2f} simulations "
                  f"(one simulation without them {rates['simulation_s']:.3f} s); a fit computes them at its "
                  f"Jacobians' points only, from the states of the run there", flush=True)
        first = None
        for w in workers:
            t0 = time.perf_counter()
            r = fit(data, params, options=OptimiserOptions(workers=w))
            wall = time.perf_counter() - t0
            d = r.estimates["subsidence"]
            same = None if first is None else all(r.estimates[n].value == first.estimates[n].value
                                                  and r.estimates[n].ci95 == first.estimates[n].ci95
                                                  for n in r.estimates)
            first = first or r
            rows.append({"rates": rates, "truth": over, "workers": w or 1, "wall_s": wall, "simulations": r.evaluations["simulations"],
                         "remote_simulations": r.evaluations.get("remote_simulations", 0),
                         "simulation_s": sim_s, "in_simulations": wall / sim_s, "chi2": r.chi2_reduced,
                         "ok": r.ok, "d_err_pct": 100 * (d.value / 3.0e-4 - 1),
                         "d_covered": bool(d.ci95[0] <= 3.0e-4 <= d.ci95[1]), "same_as_serial": same})
            print(f"mismatch fit {over}, {w or 1} worker(s): {wall:.1f} s, {rows[-1]['simulations']} simulations "
                  f"({rows[-1]['remote_simulations']} on workers; = {rows[-1]['in_simulations']:.0f} "
                  f"simulation-equivalents of {sim_s:.3f} s), chi2 {r.chi2_reduced:.3g}, exit {0 if r.ok else 1}, "
                  f"d error {rows[-1]['d_err_pct']:+.2f} %, interval covers: {rows[-1]['d_covered']}"
                  + ("" if same is None else f", estimates and intervals identical to the serial fit's: {same}"),
                  flush=True)
    return rows


def rate_costs(pset, data) -> dict:
    """Cost of the phase column's rates on ``data``'s folded grid (best of 3): computed from a run's
    states by the compiled Function (what a fit does) and by the interpreted one (the CasADi
    virtual machine, what every evaluation computed before the rates were computed on demand)."""
    from xh_dae.estimation import Simulator
    from xh_dae.estimation.simulate import fold
    from xh_dae.physics.kinematics import crank_speed

    sim = Simulator(pset)
    omega = crank_speed(pset)
    grid, _ = fold(omega * (data.time - data.time[0]), omega)
    channels = list(data.channels)
    sim.simulate(pset, grid, channels, rates=True)  # load the code

    def best(fn):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return min(times)

    out = sim.simulate(pset, grid, channels)
    t_sim = best(lambda: sim.simulate(pset, grid, channels))
    t_compiled = best(out.rates_later)
    g, X, Z, pv, _ = out.rates_later.args  # the run's states, as rates_later holds them
    t_vm = best(lambda: sim.dae.algebraic_rates(g, X, Z, pv, compiled=False))
    return {"points": int(grid.size), "simulation_s": t_sim, "compiled_s": t_compiled,
            "interpreted_s": t_vm, "compiled_in_simulations": t_compiled / t_sim,
            "interpreted_in_simulations": t_vm / t_sim}


def make_data(path: Path, seed: int) -> None:
    from xh_dae.estimation import synthesize
    from xh_dae.io import write_csv
    from xh_dae.parameters import load_parameter_set

    truth = load_parameter_set("default").updated(TRUTH)
    table, _ = synthesize(truth, noise=0.05, seed=seed, cycles=1, crank_angle=True)
    write_csv(path, table)


def run_cli(data: Path, out: Path, cache: Path) -> dict:
    env = dict(os.environ, XH_DAE_CACHE_DIR=str(cache))
    cmd = [sys.executable, "-m", "xh_dae.cli.fit", str(data), "--out", str(out), "--json", "--no-plots"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    err = proc.stderr
    summary = json.loads(proc.stdout) if proc.stdout.strip() else {}
    return {"wall_s": wall, "exit_code": proc.returncode, "compiled": len(re.findall(r"INFO: compiling ", err)),
            "reused": len(re.findall(r"INFO: reusing compiled ", err)),
            "compile_lines": [ln for ln in err.splitlines() if "compil" in ln],
            "fit_wall_s": summary.get("wall_time_s"), "converged": summary.get("converged")}


def jacobian_costs(params, data) -> dict:
    from xh_dae.estimation import ParameterVector, Problem, Simulator

    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    inertia = math.pi * params["rod_diameter"] ** 4 / 64
    u = pv.to_u({"subsidence": TRUTH["subsidence"], "reciprocating_mass": TRUTH["reciprocating_mass"],
                 "rod_bending_stiffness": TRUTH["rod_youngs_modulus"] * inertia})
    sim = Simulator(params)
    out = {}
    jac = {}
    for method in ("fd", "sensitivities"):
        prob = Problem(data, pv, sim, jacobian=method)
        prob.jacobian(u)  # compile/load, warm the cache
        t_sim, t_jac = [], []
        for _ in range(3):
            prob.forget()
            t0 = time.perf_counter()
            prob.residual(u)
            t_sim.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            jac[method] = prob.jacobian(u)
            t_jac.append(time.perf_counter() - t0)
        out[method] = {"jacobian_s": min(t_jac), "simulation_s": min(t_sim),
                       "in_simulations": min(t_jac) / min(t_sim)}
    diff = [float(np.linalg.norm(jac["fd"][:, j] - jac["sensitivities"][:, j])
                  / np.linalg.norm(jac["sensitivities"][:, j])) for j in range(3)]
    out["fd_vs_sensitivities_rel_diff"] = diff
    # parallel forward differences on a 2-worker Dask cluster (start-up timed separately)
    prob = Problem(data, pv, sim, jacobian="fd", workers=2)
    t0 = time.perf_counter()
    prob.jacobian(u)  # starts the cluster, builds/loads the model on the workers
    startup = time.perf_counter() - t0
    t_jac = []
    for _ in range(3):
        prob.forget()
        prob.residual(u)
        t0 = time.perf_counter()
        jp = prob.jacobian(u)
        t_jac.append(time.perf_counter() - t0)
    prob.close()
    out["fd_parallel_2"] = {"jacobian_s": min(t_jac), "first_call_with_cluster_start_s": startup,
                            "in_simulations": min(t_jac) / out["fd"]["simulation_s"],
                            "max_abs_diff_to_serial": float(np.max(np.abs(jp - jac["fd"])))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--keep", default=None, help="keep the work files in this directory")
    ap.add_argument("--no-mismatch", action="store_true", help="skip the mismatch fits (item 5)")
    args = ap.parse_args(argv)
    from xh_dae.estimation import fit, load_dataset
    from xh_dae.parameters import load_parameter_set

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_fit_"))
    work.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    data_path = work / "accel_1rev.csv"
    make_data(data_path, seed=0)

    # 1-2: cold process with an empty cache, then a second invocation
    cache = Path(tempfile.mkdtemp(prefix="xh_cache_", dir=work))
    cold = run_cli(data_path, work / "cold", cache)
    second = run_cli(data_path, work / "second", cache)
    print(f"cold run (fresh cache {cache}): {cold['wall_s']:.1f} s wall, exit {cold['exit_code']}, "
          f"{cold['compiled']} libraries compiled, {cold['reused']} reused")
    for ln in cold["compile_lines"]:
        print(f"    {ln}")
    print(f"second invocation: {second['wall_s']:.1f} s wall, exit {second['exit_code']}, "
          f"{second['compiled']} compiled, {second['reused']} reused")
    for ln in second["compile_lines"]:
        print(f"    {ln}")

    # 3: warm fits in this process
    params = load_parameter_set("default")
    rows = []
    for k in range(args.repeats):
        path = work / f"accel_seed{k}.csv"
        make_data(path, seed=k)
        data = load_dataset(path, period=60 / params["speed_rpm"])
        if k == 0:
            fit(data, params)  # load the compiled code into this process (not timed)
        t0 = time.perf_counter()
        r = fit(data, params)
        wall = time.perf_counter() - t0
        ev = r.evaluations
        rows.append({"seed": k, "wall_s": wall, "converged": r.converged, "identifiable": r.identifiable,
                     "simulations": ev["simulations"], "init_simulations": ev.get("initialisation_simulations"),
                     "jacobians": ev["jacobians"], "starts": len(r.initialisation["fits"]),
                     "chi2": r.chi2_reduced, "estimates": {n: e.value for n, e in r.estimates.items()},
                     "d_err_um": (r.value("subsidence") - TRUTH["subsidence"]) * 1e6,
                     "m_err_pct": 100 * (r.value("reciprocating_mass") / TRUTH["reciprocating_mass"] - 1)})
        print(f"warm fit seed {k}: {wall:.2f} s, {ev['simulations']} simulations "
              f"({ev.get('initialisation_simulations')} in the initialisation), {ev['jacobians']} Jacobians "
              f"({ev['jacobian_method']}; covariance: {ev['covariance_jacobian_method']}), "
              f"{rows[-1]['starts']} start(s), chi2 {r.chi2_reduced:.3f}, d error {rows[-1]['d_err_um']:+.3f} um, "
              f"m error {rows[-1]['m_err_pct']:+.3f} %")
    median = statistics.median(r["wall_s"] for r in rows)
    # the same fits on one worker per CPU, as xh-fit runs a single file (each fit starts and stops
    # its own cluster, as xh-fit does)
    from xh_dae.estimation import OptimiserOptions
    from xh_dae.parallel import default_workers

    n_par = default_workers()
    par = []
    for k in range(args.repeats if n_par > 1 else 0):
        data = load_dataset(work / f"accel_seed{k}.csv", period=60 / params["speed_rpm"])
        t0 = time.perf_counter()
        r = fit(data, params, options=OptimiserOptions(workers=n_par))
        par.append(time.perf_counter() - t0)
        same = all(r.estimates[n].value == rows[k]["estimates"][n] for n in r.estimates)
        print(f"warm fit seed {k} on {n_par} workers: {par[-1]:.2f} s, {r.evaluations['simulations']} simulations "
              f"({r.evaluations.get('remote_simulations', 0)} on the workers); estimates identical to the "
              f"serial fit's: {same}", flush=True)
    median_par = statistics.median(par) if par else None

    # 4: Jacobian cost
    data = load_dataset(data_path, period=60 / params["speed_rpm"])
    jc = jacobian_costs(params, data)
    pj = jc["fd_parallel_2"]
    print(f"parallel forward differences on 2 Dask workers: {pj['jacobian_s']:.3f} s = {pj['in_simulations']:.1f} "
          f"simulations (first call, starting the cluster: {pj['first_call_with_cluster_start_s']:.1f} s); "
          f"max difference to the serial Jacobian {pj['max_abs_diff_to_serial']:.1e}")
    print(f"Jacobian at the optimum: forward differences {jc['fd']['jacobian_s']:.3f} s = "
          f"{jc['fd']['in_simulations']:.1f} simulations; IDAS sensitivities {jc['sensitivities']['jacobian_s']:.3f} s = "
          f"{jc['sensitivities']['in_simulations']:.1f} simulations (one simulation {jc['fd']['simulation_s']:.3f} s); "
          f"columns differ by {', '.join(f'{100 * x:.2g} %' for x in jc['fd_vs_sensitivities_rel_diff'])}")
    mm = [] if args.no_mismatch else mismatch_fits(work, params, (None, n_par) if n_par > 1 else (None,))
    load1 = os.getloadavg()
    print(f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end (2 cores)")
    result = {
        "median_fit_s": median, "fit_s": [r["wall_s"] for r in rows], "target_median_s": 10.0,
        "workers_per_fit": n_par, "median_fit_s_parallel": median_par, "fit_s_parallel": par,
        "cold_run_s": cold["wall_s"], "cold_target_s": 90.0, "cold_compiled_libraries": cold["compiled"],
        "second_run_s": second["wall_s"], "second_run_compiled_libraries": second["compiled"],
        "second_run_reused_libraries": second["reused"],
        "simulations_median": statistics.median(r["simulations"] for r in rows),
        "jacobians_median": statistics.median(r["jacobians"] for r in rows),
        "jacobian_method": "fd (iterations), sensitivities (covariance)",
        "jacobian_fd_in_simulations": jc["fd"]["in_simulations"],
        "jacobian_sensitivities_in_simulations": jc["sensitivities"]["in_simulations"],
        "jacobian_fd_parallel2_in_simulations": jc["fd_parallel_2"]["in_simulations"],
        "dask_cluster_start_s": jc["fd_parallel_2"]["first_call_with_cluster_start_s"],
        "simulation_s": jc["fd"]["simulation_s"], "all_converged": all(r["converged"] for r in rows),
        "load_average": [load0[0], load1[0]],
    }
    if mm:
        for w in sorted({r["workers"] for r in mm}):
            sel = [r for r in mm if r["workers"] == w]
            result[f"median_fit_mismatch_s_{w}_workers"] = statistics.median(r["wall_s"] for r in sel)
            result[f"max_fit_mismatch_s_{w}_workers"] = max(r["wall_s"] for r in sel)
        default = [r for r in mm if r["workers"] == n_par] or mm
        result.update({
            "median_fit_mismatch_s": statistics.median(r["wall_s"] for r in default),
            "max_fit_mismatch_s": max(r["wall_s"] for r in default),
            "median_fit_mismatch_simulations": statistics.median(r["simulations"] for r in default),
            "median_fit_mismatch_in_simulations": statistics.median(r["in_simulations"] for r in default),
            "fit_mismatch_workers": n_par,
            "phase_rates_in_simulations": {"compiled": mm[0]["rates"]["compiled_in_simulations"],
                                           "interpreted": mm[0]["rates"]["interpreted_in_simulations"]},
            "parallel_identical_to_serial": all(r["same_as_serial"] is not False for r in mm),
            "target_median_fit_mismatch_s": 30.0, "target_max_fit_mismatch_s": 120.0,
            "fit_mismatch": mm,
        })
    print(json.dumps(result))
    return 0


if __name__ == "__main__":  # the guard also keeps Dask's spawned workers from re-running this
    sys.exit(main())
