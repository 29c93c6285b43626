r"""Monte-Carlo check of the 95 % intervals of ``xh-fit`` (linearised and profile) on the DAE.

For a few truths of the recovery study (``[profile_check]`` in ``config.toml``: truth ids of
:func:`recovery_study.draw_truths`, noise level, number of noise seeds) the same record is
synthesised with many noise seeds (study settings: revolutions, rate, random phase, no
crank-angle column) and fitted **from the truth** without the initialisation — so the search
plays no part and every fit is in the true basin — with ``ci = "profile"``. Per truth and
parameter it reports

* the Monte-Carlo scatter of the estimates (standard deviation over the seeds) against the mean
  linearised standard error (ratio > 1: the linearised covariance is too optimistic);
* the mean profile half-width over the mean linearised half-width (how much the profile widens);
* the coverage of both intervals over the seeds (the truth is known), with its binomial
  standard error.

Linearised theory. For **every** truth of the study the Jacobian of the model at the truth
(IDAS sensitivities at rtol 1e-10, two warm-up revolutions) gives the linearised estimator
:math:`\delta\hat u = (J^\mathsf{T}WJ)^{-1}J^\mathsf{T}W\varepsilon` (ε the added noise) with the true noise
weights :math:`W`; its standardised error :math:`z = \delta\hat u_i / \mathrm{se}_i` is
evaluated for the exact noise of (a) the recovery study's record at the check's noise level
(the draws of :func:`xh_dae.estimation.synthesize` are replayed from its seed), (b) the
Monte-Carlo seeds above and (c) ``draws`` fresh seeds. (c) is the coverage the linearised
interval would have if the model were linear over the scatter; (a) says whether a miss of the
study is a noise draw in the 5 % tail or a failure of the fit; (b) against the fits' scatter
says whether the fits follow the linear estimator.

Writes ``profile_check.csv`` (one row per fit), ``linear_theory.csv`` (one row per truth and
parameter) and ``profile_check.md`` into ``--out`` (default ``reports/estimation``).

Usage (from the repository root)::

    python estimation/profile_check.py [--config estimation/config.toml] [--workers 2] [--seeds N]
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from recovery_study import LABELS, draw_truths, study_record

log = logging.getLogger("profile_check")  # not under "xh_dae": run_case quietens that logger in serial runs


def run_seed(item: dict) -> dict:
    """Synthesise one record and fit it from the truth (a Dask point function)."""
    import logging as _logging

    _logging.getLogger("xh_dae").setLevel(_logging.WARNING)
    from xh_dae.estimation import OptimiserOptions
    from xh_dae.estimation.initialise import InitOptions
    from xh_dae.estimation.parameters import ParameterVector

    s = item["study"]
    params, data = study_record(s, item["truth"], item["noise"], item["seed"], item["phase"])
    from xh_dae.estimation import Problem, Simulator
    from xh_dae.estimation.optimiser import Optimiser

    opts = OptimiserOptions(ci="profile", init=InitOptions(enabled=False), thorough=None)
    t0 = time.perf_counter()
    # from the truth and the true phase: the search plays no part (module doc)
    pvec = ParameterVector(params, s["fit"], initial=item["truth"], phase=True, phase_initial=item["phase"])
    result = Optimiser(opts).run(Problem(data, pvec, Simulator(params), jacobian=opts.jacobian))
    row = {"truth_id": item["truth_id"], "seed": item["seed"], "noise": item["noise"],
           "converged": result.converged, "chi2_reduced": result.chi2_reduced,
           "fit_wall_s": time.perf_counter() - t0,
           "profile_simulations": result.evaluations.get("profile_simulations")}
    for n in s["fit"]:
        e = result.estimates[n]
        tv = item["truth"][n]
        lin = e.ci95_linear
        row.update({f"{n}_true": tv, f"{n}_est": e.value, f"{n}_stderr": e.stderr,
                    f"{n}_lin_lo": lin[0], f"{n}_lin_hi": lin[1], f"{n}_prof_lo": e.ci95[0],
                    f"{n}_prof_hi": e.ci95[1], f"{n}_method": e.ci95_method,
                    f"{n}_lin_covered": bool(lin[0] <= tv <= lin[1]),
                    f"{n}_prof_covered": bool(e.ci95[0] <= tv <= e.ci95[1])})
    return row


def linear_theory(cfg: dict, case: dict, seeds: list[int], draws: int, draw_seed: int) -> dict:
    """Standardised errors of the linearised estimator at the truth (module doc).

    Returns
    -------
    dict
        ``z_study`` (p,), ``z_seeds`` (len(seeds), p), ``z_draws`` (draws, p) for the fitted
        physical parameters, and ``n`` (samples per channel).
    """
    from xh_dae.estimation import Problem, Simulator, load_dataset, synthesize
    from xh_dae.estimation.parameters import ParameterVector
    from xh_dae.parameters import load_parameter_set
    from xh_dae.physics.kinematics import crank_speed

    s, c = cfg["study"], cfg["profile_check"]
    params = load_parameter_set(s["parameter_set"])
    truth_set = ParameterVector(params, s["fit"]).parameter_set(case["truth"])
    level = s["noise_levels"].index(c["noise"])
    study_seed = case["noise_seed"] + level  # recovery_study.main: noise_seed + index of the level
    kw = {"rate": s["rate_Hz"], "cycles": s["cycles"], "phase": case["phase"], "crank_angle": s["crank_angle"]}
    table, truth = synthesize(truth_set, noise=float(c["noise"]), seed=study_seed, **kw)
    data = load_dataset(table, period=2 * math.pi / crank_speed(params))
    pvec = ParameterVector(params, s["fit"], initial=case["truth"], phase=True, phase_initial=case["phase"])
    prob = Problem(data, pvec, Simulator(params, rtol=1e-10, warmup=2), jacobian="sensitivities")
    J = prob.jacobian(pvec.u0())
    n = data.n
    sigma = truth["noise_sigma_m_s2"]
    order = [lb for lb in table.columns if lb in sigma]  # synthesize draws the channels in this order
    w = np.concatenate([np.full(n, 1.0 / sigma[ch]) for ch in prob.channels])
    Jt = J / prob.w[:, None] * w[:, None]  # weights of the true noise levels
    A = Jt.T @ Jt
    se = np.sqrt(np.diag(np.linalg.inv(A)))
    k = len(s["fit"])

    def z_of(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        draw = {ch: rng.standard_normal(n) for ch in order}  # what synthesize adds, in σ units
        eps = np.concatenate([draw[ch] for ch in prob.channels])
        return np.linalg.solve(A, Jt.T @ eps)[:k] / se[:k]  # r = model - data = -eps at the truth

    rng = np.random.default_rng(draw_seed)
    E = rng.standard_normal((Jt.shape[0], draws))
    z_draws = (np.linalg.solve(A, Jt.T @ E)[:k] / se[:k, None]).T
    return {"z_study": z_of(study_seed), "z_seeds": np.array([z_of(sd) for sd in seeds]), "z_draws": z_draws,
            "n": n}


def summarise(df: pd.DataFrame, names) -> list[dict]:
    out = []
    for tid, g in df.groupby("truth_id"):
        for n in names:
            est = g[f"{n}_est"].to_numpy()
            tv = float(g[f"{n}_true"].iloc[0])
            se = g[f"{n}_stderr"].to_numpy()
            lin_hw = 0.5 * (g[f"{n}_lin_hi"] - g[f"{n}_lin_lo"]).to_numpy()
            prof_hw = 0.5 * (g[f"{n}_prof_hi"] - g[f"{n}_prof_lo"]).to_numpy()
            k = len(g)
            out.append({
                "truth_id": int(tid), "parameter": n, "fits": k,
                "scatter_over_se": float(np.std(est, ddof=1) / np.mean(se)),
                "rms_error_over_se": float(np.sqrt(np.mean(((est - tv) / se) ** 2))),
                "bias_over_se": float(np.mean((est - tv) / se)),
                "profile_over_linear_halfwidth": float(np.mean(prof_hw) / np.mean(lin_hw)),
                "coverage_linear": int(g[f"{n}_lin_covered"].sum()),
                "coverage_profile": int(g[f"{n}_prof_covered"].sum()),
            })
    return out


def write_markdown(path: Path, rows: list[dict], cfg: dict, meta: dict, truths: dict) -> None:
    from xh_dae.io import write_text

    c = cfg["profile_check"]
    s = cfg["study"]
    k = int(c["seeds"])
    binom = math.sqrt(0.95 * 0.05 * k)
    lines = ["# Monte-Carlo check of the 95 % intervals (linearised vs profile likelihood)", "",
             (f"Made by `python estimation/profile_check.py` ({meta['wall_s'] / 60:.1f} min on {meta['workers']} Dask "
              f"workers). Truths {', '.join(str(t) for t in c['truths'])} of the recovery study at "
              f"{c['noise'] * 100:g} % noise, {k} noise seeds each ({s['cycles']} revolutions at {s['rate_Hz']:g} Hz, "
              "a_y3 and a3, no crank-angle column: the phase is fitted). Every fit starts **at the truth** "
              "without the initialisation, so the search plays no part: what is measured is the interval "
              "itself."), "",
             ("Columns: scatter/se = standard deviation of the estimates over the seeds divided by the mean "
              "linearised standard error (1 if the linearised covariance is right); RMS z = RMS of "
              "(estimate − truth)/se; profile/linear = mean profile half-width over mean linearised half-width; "
              f"coverage out of {k} (expected {0.95 * k:.1f} ± {binom:.1f} for a correct 95 % interval)."), "",
             ("| truth | d [mm] | m3 [kg] | E·I [N m²] | parameter | scatter/se | RMS z | bias/se | profile/linear | "
              "coverage linear | coverage profile |"), "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = truths[r["truth_id"]]
        lines.append(f"| {r['truth_id']} | {t['subsidence'] * 1e3:.4g} | {t['reciprocating_mass']:.4g} | "
                     f"{t['rod_bending_stiffness']:.5g} | {LABELS[r['parameter']]} | {r['scatter_over_se']:.3g} | "
                     f"{r['rms_error_over_se']:.3g} | {r['bias_over_se']:+.2f} | {r['profile_over_linear_halfwidth']:.3f} | "
                     f"{r['coverage_linear']}/{r['fits']} | {r['coverage_profile']}/{r['fits']} |")
    theory = meta.get("theory")
    if theory is not None:
        th = theory
        draws = int(c.get("draws", 0))
        lines += ["", "## The linearised estimator at the truth (theory)", "",
                  (f"Jacobian at the truth (IDAS sensitivities, rtol 1e-10, two warm-up revolutions), true noise "
                   f"weights; z = standardised error of the linearised estimator for a given noise draw "
                   f"(`linear_theory` in `estimation/profile_check.py`). Over {draws} fresh draws z should have "
                   "standard deviation 1 and |z| ≤ 1.96 in 95 % of the draws if the linearised interval is right "
                   "for a model that is linear over the scatter. \"check seeds\" replays the noise of the fits "
                   "above: if its spread matches their scatter/se, the fits follow the linear estimator and the "
                   "spread is that of those noise draws."), "",
                  ("| truth | parameter | z std, fresh draws | coverage, fresh draws | z std, check seeds | "
                   "scatter/se of the fits |"), "|---|---|---|---|---|---|"]
        fitted = {(r["truth_id"], r["parameter"]): r for r in rows}
        for r in th[th["check_seeds"] > 0].itertuples():
            f = fitted.get((r.truth_id, r.parameter))
            lines.append(f"| {r.truth_id} | {LABELS[r.parameter]} | {r.z_std_draws:.3f} | {r.coverage_draws:.3f} | "
                         f"{r.z_std_check_seeds:.3f} | {f['scatter_over_se'] if f else float('nan'):.3g} |")
        lines += ["", (f"Every truth of the study, minimum over the parameters of the coverage over {draws} draws: "
                       f"{th['coverage_draws'].min():.3f} (maximum z std {th['z_std_draws'].max():.3f}). "
                       "Linearised z of the recovery study's own record at "
                       f"{c['noise'] * 100:g} % noise (`linear_theory.csv`, column z_study), |z| > 1.96:"), ""]
        big = th[th["z_study"].abs() > 1.96]
        if len(big):
            lines += ["| truth | parameter | z (linear theory) |", "|---|---|---|"]
            lines += [f"| {r.truth_id} | {LABELS[r.parameter]} | {r.z_study:+.2f} |" for r in big.itertuples()]
        else:
            lines.append("none.")
    lines += ["", "Files: `profile_check.csv` (one row per fit), `linear_theory.csv` (one row per truth and parameter).",
              ""]
    write_text(path, "\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(HERE / "config.toml"))
    ap.add_argument("--out", default=str(HERE.parent / "reports" / "estimation"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    with open(args.config, "rb") as fh:
        cfg = tomllib.load(fh)
    c = cfg["profile_check"]
    if args.seeds is not None:
        c["seeds"] = args.seeds
    workers = args.workers if args.workers is not None else cfg["study"].get("workers", 2)
    from xh_dae.io import write_csv
    from xh_dae.parallel import run_points
    from xh_dae.progress import ProgressBar

    cases = {cs["truth_id"]: cs for cs in draw_truths(cfg)}
    items = [{"truth_id": tid, "truth": cases[tid]["truth"], "phase": cases[tid]["phase"],
              "seed": int(c["seed"]) + 1000 * tid + k, "noise": float(c["noise"]), "study": cfg["study"]}
             for tid in c["truths"] for k in range(int(c["seeds"]))]
    wall = time.perf_counter()
    with ProgressBar("profile check", len(items), logger=log) as bar:
        res = run_points(run_seed, items, workers=workers, progress=bar)
    wall = time.perf_counter() - wall
    failed = [(it["truth_id"], it["seed"], r.error) for it, r in zip(items, res) if not r.ok]
    for f in failed:
        log.warning("fit failed: truth %s seed %s: %s", *f)
    df = pd.DataFrame([r.value for r in res if r.ok]).sort_values(["truth_id", "seed"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "profile_check.csv", df)
    rows = summarise(df, cfg["study"]["fit"])
    t_theory = time.perf_counter()
    theory_rows = []
    for tid, case in cases.items():
        seeds = [it["seed"] for it in items if it["truth_id"] == tid]
        lt = linear_theory(cfg, case, seeds, int(c.get("draws", 4000)), int(c["seed"]) + 10 ** 6 + tid)
        for j, name in enumerate(cfg["study"]["fit"]):
            zd = lt["z_draws"][:, j]
            theory_rows.append({
                "truth_id": tid, "parameter": name, "z_study": float(lt["z_study"][j]),
                "z_std_draws": float(np.std(zd)), "coverage_draws": float(np.mean(np.abs(zd) <= 1.96)),
                "check_seeds": len(seeds),
                "z_std_check_seeds": float(np.std(lt["z_seeds"][:, j], ddof=1)) if len(seeds) > 1 else float("nan")})
    theory = pd.DataFrame(theory_rows)
    write_csv(out / "linear_theory.csv", theory)
    log.info("linearised theory for %d truths in %.0f s", len(cases), time.perf_counter() - t_theory)
    write_markdown(out / "profile_check.md", rows, cfg, {"wall_s": wall, "workers": workers, "theory": theory},
                   {tid: cases[tid]["truth"] for tid in c["truths"]})
    print((out / "profile_check.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
