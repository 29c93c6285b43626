"""Benchmark of parameter sweeps (issue #5 targets).

* ``qs_1000_s``: the complete quasi-static sensitivity sweep over 1 000 subsidence values
  (0–0.5 mm) — jump angles to 1e-14 rad with AD sensitivities, central-FD check of every jump,
  branch tracking, the C/D merge located by multisection + fold Newton, API 618 rod-load
  reversal at every point — i.e. ``compute_sensitivity`` without drawing or writing the report
  (target < 0.5 s). Median of 7 warm runs; the first (cold) run, which builds the CasADi
  derivative functions, is reported separately.
* ``dae_speedup_2_workers``: the complete DAE sensitivity sweep (``compute_sensitivity(model="dae")``)
  over 100 subsidence values 0–0.5 mm — per point one IDAS run with forward sensitivities and two
  FD runs, then branch tracking and the C/D death located by multisection on DAE runs — serially
  in this process (``workers=0``) and on a local Dask cluster of 2 worker processes (target
  ≥ 1.7×). Model: the **bilateral** guide (the paper's model: its jump angles are the sign
  changes of F_n, the quantity the quasi-static sweep computes, so the two sweeps are the same
  report; and its cost per point is even along the sweep, while the contact guide's depends on
  the bounces), 4 Rayleigh–Ritz rod functions, a **coarse** output grid of 90 points per
  revolution (4°: the IDAS integration, not the output, is the work). Serial and parallel runs
  alternate, 3 each (the machine is shared), and the medians are compared:
  ``dae_speedup_2_workers`` with the cluster already running and its workers warm (each has
  built the model and loaded the compiled code from the disk cache once, as for a long sweep),
  ``dae_speedup_2_workers_incl_startup`` with the cluster start-up and that warm-up counted once.
  The parallel results are checked against the serial ones (to 1e-12), and the workers' compile
  counters must show that they loaded the ``.so`` files instead of compiling.

Run: ``python benchmarks/bench_sweep.py [--points N] [--repeats R]``. The last line printed is
one JSON object.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import time

import numpy as np

from xh_dae import load_parameter_set
from xh_dae.parallel import PointRunner
from xh_dae.analysis.sensitivity import compute_sensitivity, point_function

DAE_OPTIONS = {"guide": "bilateral", "rod_modes": 4, "points_per_rev": 90}


def _warm_worker(params, options) -> dict:
    """One DAE point in this process (builds the model, loads the compiled code); its compile counters."""
    from xh_dae.solvers import compile as c

    point_function("dae", "subsidence", 5e-4, **options)(params)
    return dict(c.STATS)


def _max_rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    den = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-300)
    return float(np.nanmax(np.abs(a - b) / den)) if a.size else 0.0


def dae_bench(n_points: int, repeats: int) -> dict:
    p = load_parameter_set("default")
    d = np.linspace(0.0, 5e-4, n_points)
    run = functools.partial(compute_sensitivity, p, "subsidence", d, model="dae", model_options=DAE_OPTIONS)
    _warm_worker(p, DAE_OPTIONS)  # compile (or load) the DAE libraries here, outside every timing
    load0 = os.getloadavg()[0]
    serial, par, serial_pts, par_pts = [], [], [], []
    t = time.perf_counter()
    with PointRunner(workers=2) as r:
        stats = r.on_workers(functools.partial(_warm_worker, p, DAE_OPTIONS))  # start + warm both workers
        startup_s = time.perf_counter() - t
        for _ in range(repeats):
            with PointRunner(workers=0) as s:
                t = time.perf_counter()
                ds = run(runner=s)
                serial.append(time.perf_counter() - t)
                serial_pts.append(ds.timings["points_s"])
            t = time.perf_counter()
            dp = run(runner=r)
            par.append(time.perf_counter() - t)
            par_pts.append(dp.timings["points_s"])
        stats_after = r.on_workers(functools.partial(_warm_worker, p, DAE_OPTIONS))
    agree = max(_max_rel(ds.jumps.theta, dp.jumps.theta), _max_rel(ds.jumps.dtheta_dk, dp.jumps.dtheta_dk),
                _max_rel(ds.fd, dp.fd), _max_rel([e.value for e in ds.events], [e.value for e in dp.events]))
    s_med, p_med = statistics.median(serial), statistics.median(par)
    mx = ds.max_rel_diff()
    return {
        "dae_speedup_2_workers": s_med / p_med,
        "dae_speedup_2_workers_incl_startup": s_med / (p_med + startup_s),
        "dae_speedup_2_workers_points_only": statistics.median(serial_pts) / statistics.median(par_pts),
        "dae_speedup_target": 1.7,
        "dae_points": n_points,
        "dae_model": DAE_OPTIONS,
        "dae_serial_s": s_med,
        "dae_2_workers_s": p_med,
        "dae_serial_runs_s": serial,
        "dae_2_workers_runs_s": par,
        "dae_cluster_startup_s": startup_s,
        "dae_point_s": s_med / n_points,
        "dae_points_phase_serial_s": statistics.median(serial_pts),
        "dae_points_phase_2_workers_s": statistics.median(par_pts),
        "dae_max_rel_diff_serial_vs_2_workers": agree,
        "dae_identical_to_serial": agree <= 1e-12,
        "dae_workers_compiled": sum(v["compiled"] for v in stats_after.values()),
        "dae_workers_reused_libraries": {k: v["reused"] for k, v in stats.items()},
        "dae_max_rel_diff_ad_fd": mx["max"],
        "dae_near_switch_jumps": mx.get("n_near_switch"),
        "dae_death_subsidence_m": [e.value for e in ds.events],
        "load_average_1min_before": load0,
        "load_average_1min": os.getloadavg()[0],
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100, help="DAE sweep points (default 100)")
    ap.add_argument("--repeats", type=int, default=3, help="serial and parallel DAE runs each (default 3)")
    args = ap.parse_args(argv)

    p = load_parameter_set("default")
    d = np.linspace(0.0, 5e-4, 1000)
    t = time.perf_counter()
    data = compute_sensitivity(p, values=d)
    cold = time.perf_counter() - t
    runs, breakdowns = [], []
    for _ in range(7):
        t = time.perf_counter()
        data = compute_sensitivity(p, values=d)
        runs.append(time.perf_counter() - t)
        breakdowns.append(data.timings)
    qs = statistics.median(runs)
    breakdown = {k: statistics.median(b[k] for b in breakdowns) for k in breakdowns[0]}
    mx = data.max_rel_diff()
    (merge,) = data.events

    dae = dae_bench(args.points, args.repeats)
    res = {
        "qs_1000_s": qs,
        "qs_1000_target_s": 0.5,
        "qs_1000_cold_s": cold,
        "qs_1000_breakdown_s": breakdown,
        "qs_1000_max_rel_diff_ad_fd": mx["max"],
        "qs_1000_merge_subsidence_m": merge.value,
        **dae,
    }
    print(f"{'case':<58}{'time [s]':>10}{'target':>9}")
    print(f"{'quasi-static sweep, 1000 d values (warm median)':<58}{qs:10.4f}{0.5:9.2f}")
    for k, v in breakdown.items():
        print(f"{'  ' + k:<58}{v:10.4f}")
    print(f"{'  same, first call (builds the AD functions)':<58}{cold:10.4f}")
    print(f"  AD vs FD max relative difference {mx['max']:.2e}; C/D merge at d = {merge.value:.15g} m")
    print(f"DAE sweep, {args.points} d values, {DAE_OPTIONS} (medians of {args.repeats})")
    print(f"{'  serial (workers=0)':<58}{dae['dae_serial_s']:10.2f}")
    print(f"{'  local Dask cluster, 2 worker processes (warm)':<58}{dae['dae_2_workers_s']:10.2f}")
    print(f"{'  cluster start-up + worker warm-up (once)':<58}{dae['dae_cluster_startup_s']:10.2f}")
    print(f"  speed-up with 2 workers: {dae['dae_speedup_2_workers']:.2f}x "
          f"({dae['dae_speedup_2_workers_incl_startup']:.2f}x including start-up; points phase alone "
          f"{dae['dae_speedup_2_workers_points_only']:.2f}x; target 1.7x); load average "
          f"{dae['load_average_1min_before']:.2f} -> {dae['load_average_1min']:.2f}")
    print(f"  serial vs 2 workers: max relative difference {dae['dae_max_rel_diff_serial_vs_2_workers']:.1e}; "
          f"libraries compiled in the workers: {dae['dae_workers_compiled']}; AD vs FD max relative difference "
          f"{dae['dae_max_rel_diff_ad_fd']:.2e} ({dae['dae_near_switch_jumps']} jumps near a switch excluded)")
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
