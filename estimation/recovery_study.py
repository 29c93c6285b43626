"""Recovery study of ``xh-fit``: random truths, synthetic data at three noise levels, fits, statistics.

For each of ``truths`` random parameter sets (drawn uniformly in the fit's scaled coordinates on
the inner part of the bounds box, see ``config.toml``) and each noise level, synthetic data are
made with :func:`xh_dae.estimation.synthesize` (the DAE at rtol 1e-10 after three warm-up
revolutions, white noise at the given fraction of each channel's RMS, a random phase and no
crank-angle column) and fitted with :func:`xh_dae.estimation.fit` from the parameter set's
values (the default initial guess) with the default options and the config's ``ci`` (``"profile"``:
profile-likelihood intervals, :mod:`xh_dae.estimation.profile`; ``"linear"``). Fits run in
parallel on Dask (:func:`xh_dae.parallel.run_points`).

Writes into ``--out`` (default ``reports/estimation``):

* ``recovery.csv`` — one row per fit: truth, estimate, standard error, 95 % interval (its
  method and open ends), the linearised interval beside it, error, covered (both), χ²,
  convergence, identifiability, simulations, profile cost, restarts (fits continued from a lower
  point the profile found, and their extra simulations), wall time;
* ``summary.md`` — per parameter and noise level: bias, RMSE, 95 % CI coverage (reported and
  linearised intervals), targets;
* ``summary.json`` — the same numbers, machine-readable;
* ``recovery.png`` — estimate vs truth and standardised errors.

Statistics per parameter and noise level (over the fits, ``e = estimate − truth``): bias
``mean(e)``, RMSE ``sqrt(mean(e²))`` (relative to the truth for the mass and E·I, in µm and
relative for d), coverage ``#{truth in 95 % interval}``, and the target count
``#{|e| <= tolerance}``.

Usage (from the repository root)::

    python estimation/recovery_study.py [--config estimation/config.toml] [--out reports/estimation]
                                        [--workers 2] [--truths N] [--noise LEVEL ...] [--report-only]
                                        [--nuisances default|none] [--resume | --restart]

``--nuisances none`` fits without the sensor bias and gain and the model nuisances (the
config's ``fit_options``, recorded in ``summary.json``), to compare with runs of the issue-4 method.

Every finished fit is also appended to ``OUT/recovery.ckpt`` (:mod:`study_run`) at once, so a
stopped run loses no finished fit: ``--resume`` continues it, ``--restart`` discards it.
"""

from __future__ import annotations

import argparse
import json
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
import study_run  # noqa: E402 - the scripts' shared run helpers, beside this file
from study_run import add_checkpoint_arguments, open_checkpoint  # noqa: E402

#: ``--nuisances none``: fit() keywords that hold every nuisance but the phase (the issue-4 method's model)
NO_NUISANCES = {"bias": False, "gain": False, "contact": []}
NAMES = ("subsidence", "reciprocating_mass", "rod_bending_stiffness")
LABELS = {"subsidence": "d", "reciprocating_mass": "m3", "rod_bending_stiffness": "E·I"}

log = logging.getLogger("recovery_study")  # not under "xh_dae": run_case quietens that logger in serial runs


def draw_truths(cfg: dict) -> list[dict]:
    """Truths, phases and noise seeds (reproducible from ``seed``)."""
    from xh_dae.estimation import ParameterVector
    from xh_dae.parameters import load_parameter_set

    s = cfg["study"]
    params = load_parameter_set(s["parameter_set"])
    pv = ParameterVector(params, s["fit"])
    rng = np.random.default_rng(s["seed"])
    m = float(s["margin"])
    cases = []
    for k in range(int(s["truths"])):
        u = rng.uniform(m, 1 - m, len(pv))
        values = pv.values(u)
        cases.append({"truth_id": k, "truth": values, "phase": float(rng.uniform(0, 2 * math.pi)),
                      "noise_seed": int(rng.integers(0, 2**31 - 1))})
    return cases


def study_record(s: dict, truth: dict, noise: float, seed: int, phase: float):
    """The study's synthetic record of one truth: ``(params, data)``.

    ``s`` is the ``[study]`` table (parameter set, fitted names, rate, revolutions, crank-angle
    column); the record is made by ``synthesize`` at ``noise`` with noise ``seed`` and ``phase``.
    """
    from xh_dae.estimation import load_dataset, synthesize
    from xh_dae.estimation.parameters import ParameterVector
    from xh_dae.parameters import load_parameter_set
    from xh_dae.physics.kinematics import crank_speed

    params = load_parameter_set(s["parameter_set"])
    truth_set = ParameterVector(params, s["fit"]).parameter_set(truth)
    table, _ = synthesize(truth_set, noise=noise, seed=seed, rate=s["rate_Hz"], cycles=s["cycles"],
                          phase=phase, crank_angle=s["crank_angle"])
    return params, load_dataset(table, period=2 * math.pi / crank_speed(params))


def study_items(cfg: dict, cases: list[dict] | None = None) -> list[dict]:
    """The study's fits: one item per truth and noise level run, each level with its own noise seeds."""
    cases = draw_truths(cfg) if cases is None else cases
    return [{**c, "noise": float(nz), "noise_seed": c["noise_seed"] + i, "study": cfg["study"]}
            for i, nz in enumerate(cfg["study"]["noise_levels"]) for c in cases
            if float(nz) in cfg["study"].get("noise_levels_run", [float(nz)])]


def run_case(item: dict) -> dict:
    """One synthetic record and its fit (a Dask point function: module level, picklable)."""
    import logging as _logging

    _logging.getLogger("xh_dae").setLevel(item.get("log_level", _logging.WARNING))
    from xh_dae.estimation import OptimiserOptions, fit

    s = item["study"]
    t0 = time.perf_counter()
    params, data = study_record(s, item["truth"], item["noise"], item["noise_seed"], item["phase"])
    t_fit = time.perf_counter()
    result = fit(data, params, s["fit"], options=OptimiserOptions(ci=s.get("ci", "linear")),
                 **s.get("fit_options", {}))
    row = {"truth_id": item["truth_id"], "noise": item["noise"], "converged": result.converged,
           "explains_data": result.explains_data,
           "identifiable": result.identifiable, "chi2_reduced": result.chi2_reduced,
           "simulations": result.evaluations["simulations"], "fit_wall_s": time.perf_counter() - t_fit,
           "synth_wall_s": t_fit - t0, "starts": len((result.initialisation or {}).get("fits", [])),
           "warmup": result.settings.get("periodicity", {}).get("warmup_revolutions"),
           "phase_true_deg": math.degrees(item["phase"]) % 360.0,
           "profile_simulations": result.evaluations.get("profile_simulations", 0),
           "profile_s": result.evaluations.get("profile_s", 0.0),
           "profile_not_used": ";".join(sorted((result.profile or {}).get("not_used") or {})),
           "restarts": result.evaluations.get("restarts", 0),
           "restart_simulations": result.evaluations.get("restart_simulations", 0)
           + result.evaluations.get("rejected_profile_simulations", 0),
           "profile_centre_drop": next((v["centre_drop"] for v in ((result.profile or {}).get("parameters")
                                                                   or {}).values()), float("nan"))}
    if "phase_deg" in result.derived:
        row["phase_fit_deg"] = result.derived["phase_deg"]["value"]
    for n in s["fit"]:
        e = result.estimates[n]
        tv = item["truth"][n]
        lin = e.ci95_linear if e.ci95_linear is not None else e.ci95
        row.update({f"{n}_true": tv, f"{n}_est": e.value, f"{n}_stderr": e.stderr, f"{n}_ci_lo": e.ci95[0],
                    f"{n}_ci_hi": e.ci95[1], f"{n}_ci_method": e.ci95_method,
                    f"{n}_ci_open": "".join("o" if o else "c" for o in e.ci95_open), f"{n}_ci_note": e.ci95_note,
                    f"{n}_err": e.value - tv, f"{n}_rel_err": (e.value - tv) / tv
                    if tv else float("nan"), f"{n}_covered": bool(e.ci95[0] <= tv <= e.ci95[1]),
                    f"{n}_lin_lo": lin[0], f"{n}_lin_hi": lin[1], f"{n}_lin_covered": bool(lin[0] <= tv <= lin[1])})
    return row


def _within(row, name, tgt) -> bool:
    err = abs(row[f"{name}_err"])
    tol = tgt.get("relative", 0.0) * abs(row[f"{name}_true"])
    return bool(err <= max(tol, tgt.get("absolute", 0.0)))


def statistics(df: pd.DataFrame, cfg: dict) -> dict:
    """Bias, RMSE, coverage and target counts per parameter and noise level."""
    targets = cfg["targets"]
    out = {}
    for noise, g in df.groupby("noise"):
        ok = g[g["status"] == "ok"]
        entry = {"fits": len(g), "failed": int((g["status"] != "ok").sum()),
                 "converged": int(ok["converged"].sum()), "identifiable": int(ok["identifiable"].sum()),
                 "median_fit_wall_s": float(ok["fit_wall_s"].median()) if len(ok) else float("nan"),
                 "median_chi2": float(ok["chi2_reduced"].median()) if len(ok) else float("nan"),
                 "explains_data": int(ok["explains_data"].sum()) if "explains_data" in ok else None}
        prof = ok[ok["profile_simulations"] > 0] if "profile_simulations" in ok else ok.iloc[:0]
        entry["profiled_fits"] = len(prof)
        entry["profile_not_used"] = 0
        if "profile_not_used" in prof:  # the reason, empty (NaN when the column has none) where it was used
            notes = prof["profile_not_used"]
            entry["profile_not_used"] = int((notes.notna() & (notes.astype(str) != "")).sum())
        entry["median_profile_simulations"] = float(prof["profile_simulations"].median()) if len(prof) else float("nan")
        entry["median_profile_s"] = float(prof["profile_s"].median()) if len(prof) else float("nan")
        if "restarts" in ok:  # fits continued from a lower point the profile found (OptimiserOptions.max_restarts)
            rs_ = ok[ok["restarts"].fillna(0) > 0]
            entry["restarted"] = {int(r["truth_id"]): {"restarts": int(r["restarts"]),
                                                       "simulations": int(r["restart_simulations"])}
                                  for _, r in rs_.iterrows()}
        for n in cfg["study"]["fit"]:
            rel = ok[f"{n}_rel_err"].to_numpy()
            err = ok[f"{n}_err"].to_numpy()
            z = (ok[f"{n}_err"] / ok[f"{n}_stderr"]).to_numpy()
            tgt = targets.get(n, {})
            entry[n] = {
                "bias_rel": float(np.mean(rel)), "rmse_rel": float(np.sqrt(np.mean(rel ** 2))),
                "bias_abs": float(np.mean(err)), "rmse_abs": float(np.sqrt(np.mean(err ** 2))),
                "median_abs_rel": float(np.median(np.abs(rel))),
                "coverage": int(ok[f"{n}_covered"].sum()), "of": len(g),
                "coverage_linear": int(ok[f"{n}_lin_covered"].sum()),
                "profile_intervals": int((ok[f"{n}_ci_method"] == "profile").sum()),
                "within_target": sum(_within(r, n, tgt) for _, r in ok.iterrows()) if tgt else None,
                "z_rms": float(np.sqrt(np.mean(z ** 2))),
            }
        out[f"{noise:g}"] = entry
    return out


def write_markdown(path: Path, stats: dict, cfg: dict, df: pd.DataFrame, meta: dict) -> None:
    from xh_dae.io import write_text

    s, t = cfg["study"], cfg["targets"]
    lines = ["# Recovery study of `xh-fit`", "",
             (f"{s['truths']} random truths × {len(s.get('noise_levels_run', s['noise_levels']))} noise level(s)"
              + (f" (only {', '.join(f'{v * 100:g} %' for v in s['noise_levels_run'])} of the config's "
                 f"{', '.join(f'{v * 100:g} %' for v in s['noise_levels'])} in this run, `--noise`)"
                 if s.get("noise_levels_run") and len(s["noise_levels_run"]) < len(s["noise_levels"]) else "")
              + ", "
             f"{s['cycles']} revolutions at {s['rate_Hz']:g} Hz, channels a_y3 and a3, "
             f"{'with' if s['crank_angle'] else 'no'} crank-angle column (the phase is "
             f"{'known' if s['crank_angle'] else 'estimated'}), fitted from the default initial guess "
             f"(d = 0.1 mm, m3 = 60 kg, E = 2.06e11 Pa) with the default options"
             f"{' and no nuisances but the phase (`--nuisances none`: ' + str(s['fit_options']) + ')' if s.get('fit_options') else ''}"
             f" and **{s.get('ci', 'linear')}** 95 % intervals. Truths uniform in the scaled "
             f"coordinates on u ∈ [{s['margin']}, {1 - s['margin']}] of the bounds (d ∈ [0, 1] mm linear, "
             "m3 ∈ [20, 200] kg and E ∈ [1e11, 3e11] Pa logarithmic). Made by `python estimation/recovery_study.py` "
             f"({meta['wall_s'] / 60:.1f} min on {meta['workers']} Dask worker(s)"
             + (f"; config `{meta['config']}`" if meta.get("config") else "") + ")."), "",
             ("Errors e = estimate − truth over the fits; bias = mean(e), RMSE = sqrt(mean(e²)), relative to the "
             "truth; coverage = number of fits whose reported 95 % interval contains the truth (profile intervals "
             "for converged fits when `ci = \"profile\"`; a fit that is not converged, e.g. reduced χ² above "
             "`chi2_max`, reports its linearised interval); coverage (linear) = the same fits' linearised "
             "intervals; target = number of fits within the issue's tolerance (d: 5 % or 2 µm, m3: 3 %, "
             "E·I: 10 %)."), "",
             ("| noise | parameter | bias | RMSE | median abs err | coverage (95 % CI) | coverage (linear) | "
              "within target | RMS of e/se |"),
             "|---|---|---|---|---|---|---|---|---|"]
    for noise, e in stats.items():
        for n in s["fit"]:
            x = e[n]
            extra = f" ({x['bias_abs'] * 1e6:+.3g} µm / {x['rmse_abs'] * 1e6:.3g} µm)" if n == "subsidence" else ""
            lines.append(f"| {float(noise) * 100:g} % | {LABELS[n]} | {100 * x['bias_rel']:+.3g} %{extra} | "
                         f"{100 * x['rmse_rel']:.3g} % | {100 * x['median_abs_rel']:.3g} % | "
                         f"{x['coverage']}/{x['of']} | {x['coverage_linear']}/{x['of']} | "
                         f"{x['within_target']}/{x['of']} | {x['z_rms']:.3g} |")
    tn = f"{t['noise']:g}"
    lines += ["", f"## Targets at {t['noise'] * 100:g} % noise", ""]
    e = stats.get(tn)
    verdicts = []
    if e:
        for n in s["fit"]:
            x = e[n]
            tol = t[n]
            tol_text = f"{tol['relative'] * 100:g} %" + (f" or {tol['absolute'] * 1e6:g} µm" if "absolute" in tol else "")
            ok_acc = x["within_target"] >= t["coverage_min"]
            ok_cov = x["coverage"] >= t["coverage_min"]
            verdicts.append(ok_acc and ok_cov)
            lines.append(f"- {LABELS[n]}: within {tol_text} in {x['within_target']}/{x['of']} fits, 95 % interval "
                         f"covers the truth in {x['coverage']}/{x['of']} (target ≥ {t['coverage_min']}) — "
                         f"{'met' if ok_acc and ok_cov else 'MISSED'}")
    lines += ["", "## Fits", "",
              (f"Median wall time per fit {np.median(df['fit_wall_s']):.1f} s (max {df['fit_wall_s'].max():.0f} s, "
              f"{meta['workers']} fit(s) at a time on 2 shared cores); {int((df['starts'] > 1).sum())} of {len(df)} "
              "fits needed more "
              "than one start (a second start of the fast pass or the thorough pass).")]
    for noise, e in stats.items():
        if e.get("profiled_fits"):
            unused = e.get("profile_not_used", 0)
            lines.append(f"- {float(noise) * 100:g} % noise: {e['converged']}/{e['fits']} converged (reduced χ² ≤ "
                         f"chi2_max), all {e['profiled_fits']} profiled: median "
                         f"{e['median_profile_simulations']:.0f} simulations, {e['median_profile_s']:.1f} s per fit "
                         "for the profile (included in the wall time)"
                         + (f"; in {unused} fit(s) the profile was not trusted and the linearised intervals are "
                            "reported (`*_ci_note` in `recovery.csv`)." if unused else "."))
        if e.get("restarted"):
            lines.append("  Restarted from a lower point the profile found (then profiled again): "
                         + ", ".join(f"truth {k} ({v['restarts']} restart(s), {v['simulations']} extra simulations "
                                     "incl. the rejected profile)" for k, v in e["restarted"].items()) + ".")
    from xh_dae.estimation import OptimiserOptions

    accept = OptimiserOptions().accept_chi2
    bad = df[(df["status"] != "ok") | (df["chi2_reduced"] > accept)]
    if len(bad):
        lines += ["", (f"Fits that did not explain the data (reduced χ² > {accept:g}, the fit's acceptance level: a "
                  "local minimum) or failed:"), "",
                  "| truth | noise | d [mm] | m3 [kg] | E·I [N m²] | χ² | d err | m3 err | E·I err |", "|---|---|---|---|---|---|---|---|---|"]
        for _, r in bad.iterrows():
            lines.append(f"| {r['truth_id']} | {r['noise'] * 100:g} % | {r['subsidence_true'] * 1e3:.4g} | "
                         f"{r['reciprocating_mass_true']:.4g} | {r['rod_bending_stiffness_true']:.5g} | "
                         f"{r['chi2_reduced']:.3g} | {r['subsidence_err'] * 1e6:+.3g} µm | "
                         f"{100 * r['reciprocating_mass_rel_err']:+.3g} % | {100 * r['rod_bending_stiffness_rel_err']:+.3g} % |")
    lines += ["", "Files: `recovery.csv` (one row per fit), `summary.json`, `recovery.png`.", ""]
    write_text(path, "\n".join(lines))


def figure(df: pd.DataFrame, cfg: dict):
    from xh_dae.plotting.style import new_figure

    names = cfg["study"]["fit"]
    fig, axes = new_figure(2, len(names), figsize=(4.2 * len(names), 7.5))
    colors = {0.01: "tab:blue", 0.05: "tab:orange", 0.10: "tab:red"}
    scale = {"subsidence": (1e3, "mm"), "reciprocating_mass": (1.0, "kg"), "rod_bending_stiffness": (1e-3, "kN m²")}
    for j, n in enumerate(names):
        ax, bx = axes[0, j], axes[1, j]
        f, unit = scale.get(n, (1.0, ""))
        for noise, g in df.groupby("noise"):
            c = colors.get(round(noise, 2), None)
            yerr = np.vstack([(g[f"{n}_est"] - g[f"{n}_ci_lo"]).clip(lower=0), (g[f"{n}_ci_hi"] - g[f"{n}_est"]).clip(lower=0)])
            ax.errorbar(g[f"{n}_true"] * f, g[f"{n}_est"] * f, yerr=yerr * f, fmt="o", ms=3,
                        color=c, label=f"{noise * 100:g} % noise", alpha=0.8)
            z = (g[f"{n}_err"] / g[f"{n}_stderr"]).clip(-10, 10)
            bx.plot(g[f"{n}_true"] * f, z, "o", ms=3, color=c, alpha=0.8)
        lo = min(df[f"{n}_true"].min(), df[f"{n}_est"].min()) * f
        hi = max(df[f"{n}_true"].max(), df[f"{n}_est"].max()) * f
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.6)
        ax.set_xlabel(f"true {LABELS[n]} [{unit}]")
        ax.set_ylabel(f"estimated {LABELS[n]} [{unit}]")
        ax.grid(alpha=0.3)
        bx.axhspan(-1.96, 1.96, color="tab:green", alpha=0.1)
        bx.axhline(0, color="k", lw=0.6)
        bx.set_xlabel(f"true {LABELS[n]} [{unit}]")
        bx.set_ylabel("(estimate − truth) / std. error (clipped ±10)")
        bx.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("xh-fit recovery study: estimates with their reported 95 % intervals (top), standardised errors "
                 "(bottom)", fontsize=10)
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(HERE / "config.toml"))
    ap.add_argument("--out", default=str(HERE.parent / "reports" / "estimation"))
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: the config's)")
    ap.add_argument("--truths", type=int, default=None, help="number of truths (default: the config's)")
    ap.add_argument("--noise", type=float, nargs="+", default=None, metavar="LEVEL",
                    help="run only these of the config's noise levels (fractions of the RMS, e.g. 0.05: the "
                         "targets' level); the report covers the levels run")
    ap.add_argument("--report-only", action="store_true",
                    help="no fits: re-make summary.md/json and recovery.png from OUT/recovery.csv")
    ap.add_argument("--nuisances", choices=("default", "none"), default="default",
                    help="none: fit without the sensor bias and gain and the model nuisances (contact, crosshead "
                         "mass), as the issue-4 method did (only the phase besides the fitted parameters)")
    add_checkpoint_arguments(ap, "recovery.ckpt")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    with open(args.config, "rb") as fh:
        cfg = tomllib.load(fh)
    if args.truths is not None:
        cfg["study"]["truths"] = args.truths
    if args.noise is not None:
        levels = [float(v) for v in cfg["study"]["noise_levels"]]
        unknown = [v for v in args.noise if not any(math.isclose(v, x) for x in levels)]
        if unknown:
            ap.error(f"--noise {unknown[0]:g} is not a noise level of {args.config} ({levels}); "
                     "pick from them (each level has its own noise seeds)")
        cfg["study"]["noise_levels_run"] = [x for x in levels if any(math.isclose(v, x) for v in args.noise)]
    if args.nuisances == "none":
        cfg["study"]["fit_options"] = dict(NO_NUISANCES)
    workers = args.workers if args.workers is not None else cfg["study"].get("workers", 2)
    from xh_dae.io import write_csv
    from xh_dae.parallel import run_points
    from xh_dae.progress import ProgressBar

    out = Path(args.out)
    if args.report_only:
        df = pd.read_csv(out / "recovery.csv", keep_default_na=False, na_values=[""])
        with open(out / "summary.json", encoding="utf-8") as fh:
            saved = json.load(fh)
        meta = saved["run"]
        for key in ("noise_levels_run", "fit_options"):  # what the run's options changed in its config
            if key in saved.get("config", {}).get("study", {}):
                cfg["study"][key] = saved["config"]["study"][key]
        _report(df, cfg, out, meta)
        return 0
    cases = draw_truths(cfg)
    items = study_items(cfg, cases)
    commit = study_run.commit()
    ck, resumed = open_checkpoint(ap, args, out / "recovery.ckpt", cfg, run_commit=commit,
                                  key=lambda it: f"{it['truth_id']}-{it['noise']!r}-{it['noise_seed']}")
    log.info("%d fits (%d truths x %d noise levels) on %d workers%s", len(items), len(cases),
             len(cfg["study"].get("noise_levels_run", cfg["study"]["noise_levels"])), workers,
             f"; {resumed} from the checkpoint" if resumed else "")
    wall = time.perf_counter()
    with ProgressBar("recovery study", len(items), logger=log) as bar:
        results = run_points(run_case, items, workers=workers, progress=bar, checkpoint=ck)
    wall = time.perf_counter() - wall
    rows = []
    for it, res in zip(items, results):
        if res.ok:
            rows.append({**res.value, "status": "ok", "error": ""})
        else:
            row = {"truth_id": it["truth_id"], "noise": it["noise"], "status": "failed", "error": res.error}
            for n in cfg["study"]["fit"]:
                row[f"{n}_true"] = it["truth"][n]
            rows.append(row)
            log.warning("fit %s at noise %g failed: %s", it["truth_id"], it["noise"], res.error)
    df = pd.DataFrame(rows).sort_values(["noise", "truth_id"]).reset_index(drop=True)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "recovery.csv", df)
    _report(df, cfg, out, {"wall_s": wall, "workers": workers, "fits": len(items), "fits_from_checkpoint": resumed,
                           "commit": commit, "finished": time.strftime("%Y-%m-%d %H:%M"),
                           "config": _relative(Path(args.config))})
    ck.remove()  # the outputs hold every fit now
    return 0


def _relative(path: Path) -> str:
    """``path`` relative to the repository root where it lies inside it (for the report's text)."""
    try:
        return path.resolve().relative_to(HERE.parent.resolve()).as_posix()
    except ValueError:
        return str(path)


def _report(df: pd.DataFrame, cfg: dict, out: Path, meta: dict) -> None:
    """summary.json, recovery.png and summary.md from the table of fits."""
    from xh_dae.io import save_figure, write_json

    stats = statistics(df, cfg)
    write_json(out / "summary.json", {"config": cfg, "statistics": stats, "run": meta})
    save_figure(figure(df[df["status"] == "ok"], cfg), out / "recovery.png")
    write_markdown(out / "summary.md", stats, cfg, df, meta)
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    sys.exit(main())
