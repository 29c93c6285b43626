r"""Mismatch study of ``xh-fit`` (issue 9 §2): truth records from a model that is not the fit's.

Every case perturbs the default parameter set's model in one way (a *class*) or several at once
(``combined``), draws d, m3 and E from the config's ranges and a noise level, makes a clean record
with :func:`xh_dae.estimation.synthesize` (20 kHz, 3 revolutions, a random starting phase, no
crank-angle column, the truth's own number of rod functions), passes it through a sensor
(:mod:`xh_dae.estimation.sensor`), writes it to a CSV file as a user's file and fits it with
:func:`xh_dae.estimation.fit` **with the library's defaults** (plus the config's optional ``[fit]``
keyword overrides). The method under test is therefore whatever ``fit()`` does when the study runs.

Classes (``estimation/mismatch.toml``; magnitudes drawn per case from seeded ranges):

============================  =================================================================
``contact``                   contact law (flores / lankarani-nikravesh) and restitution 0.3–0.8
``contact_stiffness``         contact stiffness ×0.3 … ×3 (log-uniform)
``guide_clearance``           guide clearance ×0.7 … ×1.3
``rod_modes``                 6 or 8 Rayleigh–Ritz rod functions in the truth (the fit: 4)
``crosshead_mass``            crosshead_mass = 0.6–0.9 × m3 (the fit ties them)
``sensor``                    a measurement chain: gain error per channel, causal anti-alias
                              low-pass 2–8 kHz, AR(1) coloured noise and machine harmonics, a bias
``combined``                  3–5 of the six above at once
``none``                      control: the fit's model, white noise
============================  =================================================================

The record of a channel with clean signal :math:`x` (RMS :math:`X`) at noise level :math:`\eta` is
:math:`y = \mathrm{LP}(g\,(x + h)) + e + b` (:func:`xh_dae.estimation.sensor.measure`), with noise
:math:`e` of standard deviation :math:`\eta X` — white, or AR(1) with the case's ρ in the
``sensor`` perturbation — and, only in that perturbation, gain :math:`g`, low-pass LP, harmonics
:math:`h` (amplitudes as fractions of :math:`X`) and bias :math:`b`.

Reproducibility: the set's seed gives each class its d strata and each case a ``seed``; the case's
magnitudes come from ``default_rng([seed, 0])`` and its noise from ``default_rng([seed, 1])``. The
cases are ordered round-robin over the classes, so ``--cases N`` runs a spread of classes. The
hold-out set (``[holdout]``) uses its own seed and is meant to be run once, after the method is
frozen on the study set.

Per fit (``cases.csv``, one row per case): truth and estimate of d, m3 and E·I with their 95 %
intervals, the exit code of ``xh-fit`` (``summary["exit_code"]`` of
:func:`xh_dae.estimation.batch.fit_summary`; 4 if the model could not be simulated; the error's
code if the fit raised an ``XhError``, empty for another exception), reduced χ², the
identifiability verdict and per-parameter *flags*, the interval method, simulations and wall
time. A parameter is flagged (weakly identified) if the identifiability report lists it under
``weakly_identified`` (when present), at a bound, as not identifiable, without effect, or in a
strongly correlated pair, or if the Jacobian is rank deficient and it weighs ≥ 0.3 in the
weakest combination; the messages are in ``flags``.

Statistics per set and class (:func:`statistics`), over all cases of the group (a failed fit is a
miss): share of d within 10 %, coverage of the 95 % interval of d, median half-width of that interval
relative to the true d (fits with an estimate), share with exit 0, count with exit 0 and d off by
more than 20 %, share with m3 within 10 % or flagged and with E·I within 25 % or flagged, median
and worst fit wall time, median simulations. The targets (``[targets]``) are checked on each set.

Writes into ``--out`` (default ``reports/estimation/mismatch``): ``cases.csv``, ``summary.md``,
``summary.json``, ``d_estimates.png``, ``d_error_by_class.png``, ``wall_time.png``. With ``--set study``
or ``--set holdout`` the rows of the other set already in ``cases.csv`` are kept.

Usage (from the repository root)::

    python estimation/mismatch_study.py [--config estimation/mismatch.toml] [--out DIR]
        [--set study|holdout|all] [--workers 2] [--cases N] [--report-only] [--resume | --restart]

Every finished case is also appended to ``OUT/mismatch-SET.ckpt`` (:mod:`study_run`)
at once, so a stopped run loses no finished fit: ``--resume`` continues it (same commit and
config only), ``--restart`` discards it; a plain rerun refuses to start while it exists (exit 2).
The file is deleted once ``cases.csv`` and the report are written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import tempfile
import time
import tomllib
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import study_run  # noqa: E402 - the scripts' shared run helpers, beside this file
from study_run import add_checkpoint_arguments, open_checkpoint  # noqa: E402

SETS = ("study", "holdout")
SINGLE = ("contact", "contact_stiffness", "guide_clearance", "rod_modes", "crosshead_mass", "sensor")
CLASSES = (*SINGLE, "combined", "none")
FIT_ROD_MODES = 4  # the fit's (fit()'s default); only used to describe the truth
#: report name -> (fit name, unit, short label)
QUANTITIES = {"d": ("subsidence", "m", "d"), "m3": ("reciprocating_mass", "kg", "m3"),
              "EI": ("rod_bending_stiffness", "N m^2", "E·I")}

log = logging.getLogger("mismatch_study")  # not under "xh_dae": run_case quietens that logger in serial runs


# ---------------------------------------------------------------------------------------------- cases
def _uniform(rng, lohi) -> float:
    lo, hi = (float(v) for v in lohi)
    return float(rng.uniform(lo, hi))


def _log_uniform(rng, lohi) -> float:
    lo, hi = (float(v) for v in lohi)
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _perturb(name: str, pc: dict, rng, base, m3: float, channels) -> dict:
    """One perturbation's truth overrides, rod functions, sensor and description."""
    out = {"overrides": {}, "rod_modes": None, "sensor": None, "text": ""}
    if name == "contact":
        law = str(rng.choice(pc["laws"]))
        e = _uniform(rng, pc["restitution"])
        out["overrides"] = {"contact_law": law, "restitution": e}
        out["text"] = f"restitution {e:.2f}, {law}"
    elif name == "contact_stiffness":
        f = _log_uniform(rng, pc["factor"])
        out["overrides"] = {"contact_stiffness": f * base["contact_stiffness"]}
        out["text"] = f"contact stiffness x{f:.2f}"
    elif name == "guide_clearance":
        f = _uniform(rng, pc["factor"])
        out["overrides"] = {"guide_clearance": f * base["guide_clearance"]}
        out["text"] = f"guide clearance {100 * (f - 1):+.0f} %"
    elif name == "rod_modes":
        n = int(rng.choice(pc["choices"]))
        out["rod_modes"] = n
        out["text"] = f"{n} rod functions"
    elif name == "crosshead_mass":
        f = _uniform(rng, pc["factor"])
        out["overrides"] = {"crosshead_mass": f * m3}
        out["text"] = f"crosshead mass {f:.2f} x m3"
    elif name == "sensor":
        lo, hi = (int(v) for v in pc["harmonic_orders"])
        sensor = {"cutoff_Hz": _log_uniform(rng, pc["cutoff_Hz"]), "order": int(pc["order"]),
                  "rho": _uniform(rng, pc["rho"]), "gain": {}, "bias": {}, "harmonics": {}}
        for ch in channels:
            sensor["gain"][ch] = _uniform(rng, pc["gain"])
            sensor["bias"][ch] = float(rng.choice([-1.0, 1.0])) * _uniform(rng, pc["bias"])
            orders = sorted(int(k) for k in rng.choice(np.arange(lo, hi + 1), int(pc["harmonics"]), replace=False))
            sensor["harmonics"][ch] = {"orders": orders,
                                       "amplitudes_rel": [_uniform(rng, pc["harmonic_amplitude"]) for _ in orders],
                                       "phases": [float(rng.uniform(0, 2 * math.pi)) for _ in orders]}
        out["sensor"] = sensor
        per = "; ".join(f"{c}: gain {sensor['gain'][c]:.3f}, bias {sensor['bias'][c]:+.2f} m/s^2, harmonics x"
                        + ",".join(str(k) for k in sensor["harmonics"][c]["orders"]) for c in channels)
        out["text"] = (f"low-pass {sensor['cutoff_Hz'] / 1e3:.2f} kHz (order {sensor['order']}), AR(1) noise rho "
                       f"{sensor['rho']:.2f}; {per}")
    else:
        raise ValueError(f"unknown perturbation {name!r}; valid: {', '.join(SINGLE)}")
    return out


def draw_cases(cfg: dict, which: str = "all") -> list[dict]:
    """The cases of ``which`` (``study``, ``holdout`` or ``all``), reproducible from the seeds.

    Returns
    -------
    list of dict
        Per case: ``set``, ``case`` (0-based, in run order), ``class``, ``seed``, ``perturbations``,
        ``perturbation`` (text), ``truth`` (parameter overrides of the default set: d, m3, E and the
        perturbed parameters), ``rod_modes``, ``sensor`` (or ``None``), ``noise``, ``phase`` [rad].
    """
    from xh_dae.parameters import load_parameter_set

    s = cfg["study"]
    base = load_parameter_set(s["parameter_set"])
    channels = [str(c) for c in s["channels"]]
    sets = SETS if which == "all" else (which,)
    out = []
    for set_name in sets:
        sec = cfg["study"] if set_name == "study" else cfg["holdout"]
        counts = {k: int(v) for k, v in sec["counts"].items() if int(v) > 0}
        for k in counts:
            if k not in CLASSES:
                raise ValueError(f"unknown class {k!r} in [{set_name}.counts]; valid: {', '.join(CLASSES)}")
        per_class = {}
        for cls, n in counts.items():
            rc = np.random.default_rng([int(sec["seed"]), zlib.crc32(cls.encode())])
            strata = rc.permutation(n)
            lo, hi = (float(v) for v in cfg["draw"]["subsidence"])
            d = [lo + (strata[i] + rc.uniform()) / n * (hi - lo) for i in range(n)]
            seeds = [int(v) for v in rc.integers(0, 2 ** 31 - 1, n)]
            per_class[cls] = [_case(cfg, base, channels, set_name, cls, d[i], seeds[i]) for i in range(n)]
        order = [per_class[c][r] for r in range(max(counts.values(), default=0)) for c in counts if r < counts[c]]
        for i, case in enumerate(order):
            case["case"] = i
        out.extend(order)
    return out


def _case(cfg, base, channels, set_name, cls, d, seed) -> dict:
    rng = np.random.default_rng([seed, 0])
    dr = cfg["draw"]
    m3 = _uniform(rng, dr["reciprocating_mass"])
    e_mod = _uniform(rng, dr["rod_youngs_modulus"])
    noise = _uniform(rng, dr["noise"])
    phase = float(rng.uniform(0, 2 * math.pi))
    if cls == "none":
        names = []
    elif cls == "combined":
        lo, hi = (int(v) for v in cfg["perturbations"]["combined"]["choose"])
        k = int(rng.integers(lo, hi + 1))
        names = [SINGLE[i] for i in sorted(rng.choice(len(SINGLE), k, replace=False))]
    else:
        names = [cls]
    truth = {"subsidence": float(d), "reciprocating_mass": m3, "rod_youngs_modulus": e_mod}
    rod_modes, sensor, texts = FIT_ROD_MODES, None, []
    for nm in names:
        p = _perturb(nm, cfg["perturbations"][nm], rng, base, m3, channels)
        truth.update(p["overrides"])
        rod_modes = p["rod_modes"] or rod_modes
        sensor = p["sensor"] or sensor
        texts.append(p["text"])
    return {"set": set_name, "case": -1, "class": cls, "seed": int(seed), "perturbations": names,
            "perturbation": "; ".join(texts) if texts else "none (the fit's model, white noise)",
            "truth": truth, "rod_modes": int(rod_modes), "sensor": sensor, "noise": noise, "phase": phase}


# ---------------------------------------------------------------------------------------------- one case
def make_record(case: dict, s: dict):
    """The case's measured record: ``(table, truth_params)`` (module doc)."""
    from xh_dae.estimation import synthesize
    from xh_dae.estimation.dataset import channel_label
    from xh_dae.estimation.sensor import measure
    from xh_dae.parameters import load_parameter_set

    truth = load_parameter_set(s["parameter_set"]).updated(case["truth"])
    table, _ = synthesize(truth, noise=0.0, rate=float(s["rate_Hz"]), cycles=s["cycles"], phase=case["phase"],
                          crank_angle=bool(s["crank_angle"]), rod_modes=case["rod_modes"], channels=s["channels"])
    rng = np.random.default_rng([case["seed"], 1])
    rate = float(s["rate_Hz"])
    f_run = truth["speed_rpm"] / 60.0
    sens = case["sensor"]
    for ch in s["channels"]:
        lb = channel_label(ch)
        x = table[lb].to_numpy()
        rms = float(np.sqrt(np.mean(x ** 2)))
        sigma = case["noise"] * rms
        if sens is None:
            y = measure(x, rate, noise_sigma=sigma, rng=rng)
        else:
            h = sens["harmonics"][ch]
            y = measure(x, rate, gain=sens["gain"][ch], cutoff=sens["cutoff_Hz"], order=sens["order"],
                        noise_sigma=sigma, rho=sens["rho"], bias=sens["bias"][ch],
                        harmonic=(f_run, h["orders"], [a * rms for a in h["amplitudes_rel"]], h["phases"]),
                        rng=rng)
        table[lb] = y
    return table, truth


def fit_kwargs(fit_cfg: dict | None) -> dict:
    """Keyword arguments of ``fit()`` from the config's ``[fit]`` table (``options`` -> OptimiserOptions)."""
    from xh_dae.estimation import OptimiserOptions

    kw = dict(fit_cfg or {})
    if isinstance(kw.get("options"), dict):
        kw["options"] = _replace(OptimiserOptions(), kw["options"], "[fit.options]")
    return kw


def _replace(obj, values: dict, where: str):
    """``obj`` (a dataclass) with ``values``: nested tables update nested dataclasses, lists become tuples
    where the field holds a tuple (TOML has no tuples)."""
    fields = {f.name for f in dataclasses.fields(obj)}
    upd = {}
    for k, v in values.items():
        if k not in fields:
            raise ValueError(f"{where} {k!r} is not a field of {type(obj).__name__}")
        cur = getattr(obj, k)
        if isinstance(v, dict) and dataclasses.is_dataclass(cur):
            v = _replace(cur, v, f"{where[:-1]}.{k}]")
        elif isinstance(v, list) and isinstance(cur, tuple):
            v = tuple(v)
        upd[k] = v
    return dataclasses.replace(obj, **upd)


def weak_flags(ident: dict, names) -> tuple[dict, list[str]]:
    """Which of ``names`` the identifiability report flags as weakly identified, and the messages (module doc)."""
    keys = ("weakly", "not identifiable", "at a bound", "strongly correlated", "no effect")
    msgs = [m for m in ident.get("messages", []) if any(k in m for k in keys)]
    flags = {}
    weak = set(ident.get("weakly_identified") or [])
    for n in names:
        f = n in weak or n in (ident.get("at_bound") or []) or n in (ident.get("ci_wider_than_bounds") or []) \
            or n in (ident.get("no_effect") or []) or any(n in m for m in msgs) \
            or any(n in p.get("pair", []) for p in ident.get("correlated_pairs") or [])
        if ident.get("singular_ratio", 1.0) < 1e-8 and abs((ident.get("weakest_combination") or {}).get(n, 0)) >= 0.3:
            f = True
        flags[n] = bool(f)
    if ident.get("singular_ratio", 1.0) < 1e-8:
        msgs += [m for m in ident.get("messages", []) if "rank deficient" in m and m not in msgs]
    return flags, msgs


def _estimate(summary: dict, name: str):
    e = (summary.get("estimates") or {}).get(name) or (summary.get("derived") or {}).get(name)
    if not e:
        return float("nan"), (float("nan"), float("nan")), ""
    ci = e.get("ci95") or (float("nan"), float("nan"))
    return float(e["value"]), (float(ci[0]), float(ci[1])), str(e.get("ci95_method", ""))


def study_items(cfg: dict, cases: list[dict]) -> list[dict]:
    """The study's fits: one item per case, with the config's ``[study]`` and ``[fit]`` tables."""
    return [{"case": c, "study": cfg["study"], "fit": cfg["fit"]} for c in cases]


def run_case(item: dict) -> dict:
    """Make one case's record and fit it (a Dask point function: module level, picklable)."""
    import logging as _logging

    _logging.getLogger("xh_dae").setLevel(item.get("log_level", _logging.WARNING))
    from xh_dae.errors import EXIT_SOLVER
    from xh_dae.estimation import fit, load_dataset
    from xh_dae.estimation.batch import fit_summary
    from xh_dae.io import write_csv
    from xh_dae.parameters import load_parameter_set
    from xh_dae.physics.kinematics import crank_speed
    from xh_dae.physics.rod import bending_stiffness

    case, s = item["case"], item["study"]
    row = case_row(case)
    t0 = time.perf_counter()
    try:
        table, truth = make_record(case, s)
    except Exception as e:  # noqa: BLE001 - a case whose truth cannot be simulated is a row, not a stop
        row.update(status="synth error", error=f"{type(e).__name__}: {e}", synth_wall_s=time.perf_counter() - t0)
        return row
    row["EI_true [N m^2]"] = bending_stiffness(truth)
    row.update({"contact_law": truth["contact_law"], "restitution": truth["restitution"],  # the truth's, perturbed or not
                "contact_stiffness [N/m^1.5]": truth["contact_stiffness"], "guide_clearance [m]": truth["guide_clearance"],
                "crosshead_mass [kg]": truth["crosshead_mass"]})
    row["synth_wall_s"] = time.perf_counter() - t0
    params = load_parameter_set(s["parameter_set"])
    t_fit = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="xh_mismatch_") as tmp:
            path = Path(tmp) / f"{case['set']}-{case['case']:03d}.csv"
            write_csv(path, table)
            data = load_dataset(path, period=2 * math.pi / crank_speed(params))
            result = fit(data, params, **fit_kwargs(item.get("fit")))
            row["wall_s"] = time.perf_counter() - t_fit
            summary = fit_summary(result, data, params, {"study": "mismatch", "fit": item.get("fit") or {}},
                                  path.name)
    except Exception as e:  # noqa: BLE001 - a failed fit is a row with its error
        row.update(status="fit error", error=f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}",
                   exit_code=getattr(e, "exit_code", float("nan")), wall_s=time.perf_counter() - t_fit)
        return row
    fitted = getattr(result, "fitted", True)
    row["status"] = "ok" if fitted else "not simulated"
    row["exit_code"] = summary["exit_code"] if fitted else EXIT_SOLVER
    ev = summary.get("evaluations") or {}
    ident = summary.get("identifiability") or {}
    flags, msgs = weak_flags(ident, [QUANTITIES[q][0] for q in QUANTITIES])
    row.update({"chi2_reduced": summary.get("chi2_reduced"), "converged": summary.get("converged"),
                "explains_data": summary.get("explains_data"), "identifiable": summary.get("identifiable"),
                "simulations": ev.get("simulations"), "profile_simulations": ev.get("profile_simulations", 0),
                "flags": " | ".join(msgs), "message": summary.get("message", "")})
    widening = (summary.get("settings") or {}).get("model_error") or {}
    row["model_error_factor"] = widening.get("factor", 1.0)  # the d interval's widening (1: none)
    row["dof"] = widening.get("dof", float("nan"))
    for q, (name, unit, _) in QUANTITIES.items():
        v, ci, method = _estimate(summary, name)
        row.update({f"{q}_est [{unit}]": v, f"{q}_ci_lo [{unit}]": ci[0], f"{q}_ci_hi [{unit}]": ci[1],
                    f"{q}_flagged": flags[name]})
        if q == "d":
            row["interval_method"] = summary.get("interval_method") or method or summary.get("ci_method", "")
    if "phase_deg" in (summary.get("derived") or {}):
        row["phase_est [deg]"] = summary["derived"]["phase_deg"]["value"]
    known = {QUANTITIES[q][0] for q in QUANTITIES}
    for name, e in (summary.get("estimates") or {}).items():  # nuisance and further parameters, as fitted
        if name not in known:
            row[f"est {name} [{e.get('unit', '')}]"] = e.get("value")
    print(f"[mismatch] {case['set']} case {case['case']} ({case['class']}): d {case['truth']['subsidence'] * 1e3:.3f}"
          f" -> {row['d_est [m]'] * 1e3:.3f} mm, exit {row['exit_code']}, {row['wall_s']:.0f} s, "
          f"{row['simulations']} simulations", file=sys.stderr, flush=True)
    return row


def case_row(case: dict) -> dict:
    """The truth part of a case's row (also the whole row of a case whose fit did not run)."""
    tr = case["truth"]
    sens = case["sensor"] or {}
    row = {"set": case["set"], "case": case["case"], "class": case["class"], "perturbation": case["perturbation"],
           "seed": case["seed"], "noise": case["noise"], "noise_kind": "AR(1)" if sens else "white",
           "phase_true [deg]": math.degrees(case["phase"]),
           "d_true [m]": tr["subsidence"], "d_est [m]": float("nan"), "d_ci_lo [m]": float("nan"),
           "d_ci_hi [m]": float("nan"), "exit_code": float("nan"), "wall_s": float("nan"),
           "simulations": float("nan"), "m3_true [kg]": tr["reciprocating_mass"],
           "E_true [Pa]": tr["rod_youngs_modulus"], "EI_true [N m^2]": float("nan"),
           "contact_law": tr.get("contact_law", ""), "restitution": tr.get("restitution", float("nan")),
           "contact_stiffness [N/m^1.5]": tr.get("contact_stiffness", float("nan")),
           "guide_clearance [m]": tr.get("guide_clearance", float("nan")),
           "crosshead_mass [kg]": tr.get("crosshead_mass", float("nan")), "rod_modes": case["rod_modes"],
           "lowpass [Hz]": sens.get("cutoff_Hz", float("nan")), "rho": sens.get("rho", float("nan")),
           "status": "not run", "error": ""}
    return row


# ---------------------------------------------------------------------------------------------- statistics
def _bool(series: pd.Series) -> pd.Series:
    return series.map(lambda v: v is True or v == 1 or str(v).strip().lower() in ("true", "1", "1.0")).astype(bool)


def group_statistics(g: pd.DataFrame, t: dict) -> dict:
    """The per-group numbers of the module doc (``g``: rows of cases.csv)."""
    n = len(g)
    ok = (g["status"] == "ok").to_numpy() & np.isfinite(g["d_est [m]"].to_numpy(dtype=float))
    d, dt = g["d_est [m]"].to_numpy(dtype=float), g["d_true [m]"].to_numpy(dtype=float)
    lo, hi = g["d_ci_lo [m]"].to_numpy(dtype=float), g["d_ci_hi [m]"].to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        rel = np.abs(d - dt) / dt
        within = ok & (rel <= t["d_within"])
        covered = ok & (lo <= dt) & (dt <= hi)
        half = ((hi - lo) / 2 / dt)[ok]
        exit0 = g["exit_code"].to_numpy(dtype=float) == 0
        bad = exit0 & ok & (rel > t["exit0_d_off"])
        out = {}
        for q, tol in (("m3", t["m3_within"]), ("EI", t["EI_within"])):
            unit = QUANTITIES[q][1]
            e = g[f"{q}_est [{unit}]"].to_numpy(dtype=float) if f"{q}_est [{unit}]" in g else np.full(n, np.nan)
            tr = g[f"{q}_true [{unit}]"].to_numpy(dtype=float)
            fl = _bool(g[f"{q}_flagged"]).to_numpy() if f"{q}_flagged" in g else np.zeros(n, bool)
            out[q] = int((ok & ((np.abs(e - tr) / tr <= tol) | fl)).sum())
    wall = g["wall_s"].to_numpy(dtype=float)[ok]
    sims = g["simulations"].to_numpy(dtype=float)[ok]

    def share(k):
        return k / n if n else float("nan")

    return {"cases": n, "fitted": int(ok.sum()), "failed": int(n - ok.sum()),
            "d_within": int(within.sum()), "d_within_share": share(int(within.sum())),
            "covered": int(covered.sum()), "coverage": share(int(covered.sum())),
            "median_half_width_rel": float(np.median(half)) if half.size else float("nan"),
            "exit0": int(exit0.sum()), "exit0_share": share(int(exit0.sum())),
            "exit0_d_off": int(bad.sum()),
            "m3_ok": out["m3"], "m3_ok_share": share(out["m3"]), "EI_ok": out["EI"], "EI_ok_share": share(out["EI"]),
            "median_wall_s": float(np.median(wall)) if wall.size else float("nan"),
            "max_wall_s": float(np.max(wall)) if wall.size else float("nan"),
            "median_simulations": float(np.median(sims)) if sims.size else float("nan")}


def coverage_by_method(g: pd.DataFrame, cfg: dict, kappa: float) -> dict:
    """Coverage and median relative half-width of d's 95 % interval, by interval method.

    ``sandwich``: the recorded interval divided by its recorded model-error widening (the
    sandwich-or-linearised interval alone); ``model-error``: that interval widened by
    :func:`xh_dae.estimation.result.model_error_factor` at ``kappa`` from the recorded reduced χ²
    and degrees of freedom (for rows without ``dof``: residuals of the config's record, two
    channels, minus 11 parameters). d is linear in the fit's coordinates, so the widening
    scales its half-width exactly.
    """
    from xh_dae.estimation.result import model_error_factor
    from xh_dae.parameters import load_parameter_set

    s = cfg["study"]
    rpm = float(load_parameter_set(s["parameter_set"])["speed_rpm"])
    n_default = len(s["channels"]) * round(s["cycles"] * 60.0 / rpm * s["rate_Hz"]) - 11
    dt = g["d_true [m]"].to_numpy(dtype=float)
    est = g["d_est [m]"].to_numpy(dtype=float)
    half = (g["d_ci_hi [m]"].to_numpy(dtype=float) - g["d_ci_lo [m]"].to_numpy(dtype=float)) / 2
    rec = g["model_error_factor"].to_numpy(dtype=float) if "model_error_factor" in g else np.ones(len(g))
    rec = np.where(np.isfinite(rec), rec, 1.0)
    dof = g["dof"].to_numpy(dtype=float) if "dof" in g else np.full(len(g), np.nan)
    dof = np.where(np.isfinite(dof), dof, n_default)
    chi2 = g["chi2_reduced"].to_numpy(dtype=float)
    base = half / rec
    widened = base * np.array([model_error_factor(c, int(k), kappa) if np.isfinite(c) else np.nan
                               for c, k in zip(chi2, dof)])
    out = {}
    for name, h in (("sandwich", base), ("sandwich+model-error", widened)):
        ok = np.isfinite(est) & np.isfinite(h)
        cov = ok & (np.abs(est - dt) <= h)
        out[name] = {"covered": int(cov.sum()), "cases": len(g), "coverage": float(cov.sum() / len(g)) if len(g) else
                     float("nan"), "median_half_width_rel": float(np.median((h / dt)[ok])) if ok.any() else float("nan")}
    out["kappa"] = kappa
    return out


def statistics(df: pd.DataFrame, cfg: dict) -> dict:
    """Per set: per class and ``all`` (:func:`group_statistics`), and the targets with met/missed."""
    t = cfg["targets"]
    out = {}
    for set_name in SETS:
        g = df[df["set"] == set_name]
        if not len(g):
            continue
        classes = [c for c in CLASSES if c in set(g["class"])] + sorted(set(g["class"]) - set(CLASSES))
        per = {c: group_statistics(g[g["class"] == c], t) for c in classes}
        per["all"] = group_statistics(g, t)
        methods = g["interval_method"].fillna("").astype(str) if "interval_method" in g else pd.Series([], dtype=str)
        from xh_dae.estimation.result import MODEL_ERROR_KAPPA

        out[set_name] = {"classes": per, "targets": targets(per["all"], t),
                         "interval_methods": {k: int(v) for k, v in methods[methods != ""].value_counts().items()},
                         "coverage_by_method": coverage_by_method(g, cfg, MODEL_ERROR_KAPPA)}
    return out


def targets(a: dict, t: dict) -> list[dict]:
    """Issue 9's targets (§3, and the speed of §6) for one set's ``all`` statistics."""
    lo, hi = t["coverage"]
    pc = 100.0

    def row(text, value, met):
        return {"target": text, "value": value, "met": bool(met)}

    return [
        row(f"d within {t['d_within'] * pc:g} % in ≥ {t['d_within_share'] * pc:g} % of cases",
            f"{a['d_within']}/{a['cases']} ({a['d_within_share'] * pc:.0f} %)", a["d_within_share"] >= t["d_within_share"]),
        row(f"95 % interval of d covers the truth in {lo * pc:g}–{hi * pc:g} % of cases",
            f"{a['covered']}/{a['cases']} ({a['coverage'] * pc:.0f} %)", lo <= a["coverage"] <= hi),
        row(f"median half-width of the d interval ≤ {t['half_width_max'] * pc:g} % of d",
            f"{a['median_half_width_rel'] * pc:.2f} %", a["median_half_width_rel"] <= t["half_width_max"]),
        row(f"no fit with exit 0 and d off by > {t['exit0_d_off'] * pc:g} %", f"{a['exit0_d_off']}",
            a["exit0_d_off"] == 0),
        row(f"m3 within {t['m3_within'] * pc:g} % or flagged, every case", f"{a['m3_ok']}/{a['cases']}",
            a["m3_ok"] == a["cases"]),
        row(f"E·I within {t['EI_within'] * pc:g} % or flagged, every case", f"{a['EI_ok']}/{a['cases']}",
            a["EI_ok"] == a["cases"]),
        row(f"§6: median fit wall time ≤ {t['median_wall_s']:g} s", f"{a['median_wall_s']:.1f} s",
            a["median_wall_s"] <= t["median_wall_s"]),
        row(f"§6: worst fit wall time ≤ {t['max_wall_s']:g} s", f"{a['max_wall_s']:.1f} s",
            a["max_wall_s"] <= t["max_wall_s"]),
    ]


# ---------------------------------------------------------------------------------------------- report
def _pct(x) -> str:
    return "–" if not np.isfinite(x) else f"{100 * x:.0f} %"


def _num(x, fmt: str = ".4g") -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "–"
    if not np.isfinite(x):
        return "–"
    return format(int(x), fmt) if fmt == "d" else format(x, fmt)


def _frac(k, n) -> str:
    return f"{k}/{n}"


def write_markdown(path: Path, stats: dict, cfg: dict, df: pd.DataFrame, meta: dict) -> None:
    from xh_dae.io import write_text

    s, t = cfg["study"], cfg["targets"]
    lines = ["# Mismatch study of `xh-fit`", "",
             (f"Truth records from a model that differs from the fit's (issue 9 §2): {s['rate_Hz'] / 1e3:g} kHz, "
              f"{s['cycles']} revolutions, channels {', '.join(s['channels'])}, a random starting phase, "
              f"{'a' if s['crank_angle'] else 'no'} crank-angle column; d ∈ "
              f"[{cfg['draw']['subsidence'][0] * 1e3:g}, {cfg['draw']['subsidence'][1] * 1e3:g}] mm (stratified per "
              f"class), m3 ∈ [{cfg['draw']['reciprocating_mass'][0]:g}, {cfg['draw']['reciprocating_mass'][1]:g}] kg, "
              f"E ∈ [{cfg['draw']['rod_youngs_modulus'][0]:.3g}, {cfg['draw']['rod_youngs_modulus'][1]:.3g}] Pa, noise "
              f"{cfg['draw']['noise'][0] * 100:g}–{cfg['draw']['noise'][1] * 100:g} % of each channel's RMS. Each "
              "record is written to a CSV file and fitted by `xh_dae.estimation.fit(dataset, params"
              + (", **[fit]" if cfg.get("fit") else "") + ")` with the library's defaults"
              + (f" and the overrides `{json.dumps(cfg['fit'])}`" if cfg.get("fit") else "")
              + ". Made by `python estimation/mismatch_study.py` (config `estimation/mismatch.toml`)."), "",
             ("Columns: share of cases with d within 10 % of the truth; coverage of the 95 % interval of d; median "
              "half-width of that interval relative to the true d (fits with an estimate); share with exit code 0; "
              "count with exit 0 and d off by more than 20 %; m3 within 10 % or flagged as weakly identified; E·I "
              "within 25 % or flagged; median and worst fit wall time; median simulations. Shares are over all "
              "cases of the row (a failed fit counts as a miss)."), ""]
    for set_name in SETS:
        if set_name not in stats:
            continue
        st = stats[set_name]
        m = (meta.get("runs") or {}).get(set_name, {})
        title = "Study set" if set_name == "study" else "Hold-out set (its own seed; run once the method is frozen)"
        run = (f" Run: {m.get('cases', '?')} cases in {m.get('wall_s', float('nan')) / 60:.1f} min on "
               f"{m.get('workers', '?')} worker(s), commit `{m.get('commit', '?')}`, {m.get('finished', '')}."
               if m else "")
        methods = ", ".join(f"{k} ({v})" for k, v in st["interval_methods"].items()) or "–"
        lines += [f"## {title}", "", f"Interval method of d: {methods}.{run}", "",
                  ("| class | cases | d within 10 % | coverage (95 %) | median half-width / d | exit 0 | exit 0, d off "
                   "> 20 % | m3 ≤ 10 % or flagged | E·I ≤ 25 % or flagged | wall median / worst [s] | median "
                   "simulations | failed |"),
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for c, x in st["classes"].items():
            name = f"**{c}**" if c == "all" else c
            lines.append(f"| {name} | {x['cases']} | {_frac(x['d_within'], x['cases'])} ({_pct(x['d_within_share'])}) "
                         f"| {_frac(x['covered'], x['cases'])} ({_pct(x['coverage'])}) | "
                         f"{100 * x['median_half_width_rel']:.2f} % | {_frac(x['exit0'], x['cases'])} | "
                         f"{x['exit0_d_off']} | {_frac(x['m3_ok'], x['cases'])} | {_frac(x['EI_ok'], x['cases'])} | "
                         f"{x['median_wall_s']:.0f} / {x['max_wall_s']:.0f} | {x['median_simulations']:.0f} | "
                         f"{x['failed']} |")
        cbm = st.get("coverage_by_method") or {}
        if cbm:
            lines += ["", (f"Coverage of d's 95 % interval by method ({set_name}; `sandwich`: the recorded interval without "
                           "its model-error widening; `sandwich+model-error`: widened by the library's κ = "
                           f"{cbm['kappa']:g} from each fit's χ², `xh_dae.estimation.result.model_error_factor`):"), "",
                      "| method | coverage | median half-width / d |", "|---|---|---|"]
            for name in ("sandwich", "sandwich+model-error"):
                x = cbm[name]
                lines.append(f"| {name} | {x['covered']}/{x['cases']} ({_pct(x['coverage'])}) | "
                             f"{100 * x['median_half_width_rel']:.2f} % |")
        lines += ["", f"Targets ({set_name}):", ""]
        for tg in st["targets"]:
            lines.append(f"- {tg['target']}: {tg['value']} — {'met' if tg['met'] else 'MISSED'}")
        lines.append("- no regression of the recovery study: not measured here (`estimation/recovery_study.py`)")
        g = df[df["set"] == set_name]
        with np.errstate(invalid="ignore"):
            rel = (g["d_est [m]"] - g["d_true [m]"]) / g["d_true [m]"]
            miss = g[(g["status"] != "ok") | ~(rel.abs() <= t["d_within"])
                     | ~((g["d_ci_lo [m]"] <= g["d_true [m]"]) & (g["d_true [m]"] <= g["d_ci_hi [m]"]))]
        if len(miss):
            lines += ["", f"Cases with d off by more than {t['d_within'] * 100:g} %, an interval that misses the truth, "
                      "or a failed fit:", "",
                      "| case | class | perturbation | d true [mm] | d est [mm] | 95 % interval [mm] | exit | χ² | note |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for _, r in miss.iterrows():
                note = r["error"] if isinstance(r.get("error"), str) and r["error"] else ""
                chi2 = r.get("chi2_reduced", float("nan"))
                ex = r["exit_code"]
                ci = (f"[{_num(r['d_ci_lo [m]'] * 1e3)}, {_num(r['d_ci_hi [m]'] * 1e3)}]"
                      if np.isfinite(float(r["d_ci_lo [m]"])) else "–")
                lines.append(f"| {r['case']} | {r['class']} | {r['perturbation']} | {_num(r['d_true [m]'] * 1e3)} | "
                             f"{_num(r['d_est [m]'] * 1e3)} | {ci} | {_num(ex, 'd')} | {_num(chi2, '.3g')} | {note} |")
        lines.append("")
    lines += ["Files: `cases.csv` (one row per case), `summary.json`, `d_estimates.png`, `d_error_by_class.png`, "
              "`wall_time.png`.", ""]
    write_text(path, "\n".join(lines))


def _colors(classes) -> dict:
    cmap = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
            "tab:olive", "tab:cyan"]
    return {c: cmap[i % len(cmap)] for i, c in enumerate(classes)}


def figures(df: pd.DataFrame) -> dict:
    """``{file name: Figure}``: d estimate vs truth, relative error of d per class, wall time per case."""
    from xh_dae.plotting.style import new_figure

    classes = [c for c in CLASSES if c in set(df["class"])] + sorted(set(df["class"]) - set(CLASSES))
    col = _colors(classes)
    ok = df[df["status"] == "ok"]
    out = {}
    fig, axes = new_figure(1, 2, figsize=(11.0, 4.8))
    hi = 1e3 * max(df["d_true [m]"].max(), ok["d_est [m]"].max() if len(ok) else 0) * 1.05
    for ax, set_name in zip(axes[0], SETS):
        g = ok[ok["set"] == set_name]
        for c in classes:
            h = g[g["class"] == c]
            if not len(h):
                continue
            yerr = np.vstack([(h["d_est [m]"] - h["d_ci_lo [m]"]).clip(lower=0),
                              (h["d_ci_hi [m]"] - h["d_est [m]"]).clip(lower=0)]) * 1e3
            ax.errorbar(h["d_true [m]"] * 1e3, h["d_est [m]"] * 1e3, yerr=yerr, fmt="o", ms=4, capsize=2,
                        color=col[c], label=c, alpha=0.85)
        x = np.array([0.0, hi])
        ax.plot(x, x, "k-", lw=0.7)
        ax.fill_between(x, 0.9 * x, 1.1 * x, color="k", alpha=0.08, label="±10 %")
        ax.set_xlim(0, hi)
        ax.set_ylim(0, hi)
        ax.set_xlabel("true d [mm]")
        ax.set_ylabel("estimated d [mm] (95 % interval)")
        ax.set_title(f"{set_name} set ({len(df[df['set'] == set_name])} cases)", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=2)
    out["d_estimates.png"] = fig

    fig, axes = new_figure(1, 1, figsize=(9.0, 4.5))
    ax = axes[0, 0]
    for i, c in enumerate(classes):
        for set_name, dx, mk in (("study", -0.15, "o"), ("holdout", 0.15, "s")):
            h = ok[(ok["class"] == c) & (ok["set"] == set_name)]
            if not len(h):
                continue
            rel = 100 * (h["d_est [m]"] - h["d_true [m]"]) / h["d_true [m]"]
            ax.plot(np.full(len(h), i + dx), rel, mk, ms=5, color=col[c], alpha=0.85, mfc="none" if mk == "s" else None,
                    label=set_name if i == 0 else None)
    ax.axhspan(-10, 10, color="tab:green", alpha=0.1)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlim(-0.5, len(classes) - 0.5)
    ax.set_xticks(range(len(classes)))
    ax.set_xticklabels(classes, rotation=20, fontsize=8)
    ax.set_xlabel("perturbation class (circles: study, squares: hold-out)")
    ax.set_ylabel("relative error of d, (estimate − truth) / truth [%]")
    ax.grid(alpha=0.3)
    out["d_error_by_class.png"] = fig

    fig, axes = new_figure(1, 1, figsize=(10.0, 4.2))
    ax = axes[0, 0]
    order = ordered(df)
    for c in classes:
        h = order[(order["class"] == c) & np.isfinite(order["wall_s"].astype(float))]
        ax.bar(h.index, h["wall_s"].astype(float), color=col[c], label=c)
    for y, lab in ((30, "30 s"), (120, "120 s")):
        ax.axhline(y, color="k", ls="--", lw=0.7)
        ax.annotate(lab, (0, y), xytext=(2, 2), textcoords="offset points", fontsize=8)
    n_study = int((order["set"] == "study").sum())
    if 0 < n_study < len(order):
        ax.axvline(n_study - 0.5, color="k", lw=1)
    ax.set_xlabel("case (study, then hold-out) [-]")
    ax.set_ylabel("fit wall time [s]")
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3, axis="y")
    out["wall_time.png"] = fig
    return out


def build_report(df: pd.DataFrame, cfg: dict, out: Path, meta: dict) -> dict:
    """summary.json, summary.md and the figures from the table of cases; returns the statistics."""
    from xh_dae.io import save_figure, write_json

    stats = statistics(df, cfg)
    write_json(out / "summary.json", {"config": cfg, "statistics": stats, "run": meta})
    for name, fig in figures(df).items():
        save_figure(fig, out / name)
    write_markdown(out / "summary.md", stats, cfg, df, meta)
    return stats


def ordered(df: pd.DataFrame) -> pd.DataFrame:
    """The rows in run order: the study set, then the hold-out set, each by case."""
    rank = {k: i for i, k in enumerate(SETS)}
    return df.sort_values(["set", "case"], key=lambda s: s.map(rank) if s.name == "set" else s).reset_index(drop=True)


def read_cases(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, keep_default_na=False, na_values=[""])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(HERE / "mismatch.toml"))
    ap.add_argument("--out", default=str(HERE.parent / "reports" / "estimation" / "mismatch"))
    ap.add_argument("--set", dest="which", choices=("study", "holdout", "all"), default="study",
                    help="cases to run (default study; the hold-out set once the method is frozen)")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: the config's)")
    ap.add_argument("--cases", type=int, default=None, metavar="N", help="run only the first N cases of the set (smoke test; use another --out: "
                         "the set's rows in OUT/cases.csv are replaced)")
    ap.add_argument("--report-only", action="store_true",
                    help="no fits: rebuild summary.md/json and the figures from OUT/cases.csv")
    add_checkpoint_arguments(ap, "mismatch-SET.ckpt")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    with open(args.config, "rb") as fh:
        cfg = tomllib.load(fh)
    cfg.setdefault("fit", {})
    out = Path(args.out)
    from xh_dae.io import write_csv

    if args.report_only:
        df = read_cases(out / "cases.csv")
        meta = {}
        if (out / "summary.json").exists():
            with open(out / "summary.json", encoding="utf-8") as fh:
                meta = json.load(fh).get("run", {})
        build_report(df, cfg, out, meta)
        print((out / "summary.md").read_text())
        return 0
    from xh_dae.parallel import run_points
    from xh_dae.progress import ProgressBar

    workers = args.workers if args.workers is not None else int(cfg["study"].get("workers", 2))
    cases = draw_cases(cfg, args.which)
    if args.cases is not None:
        cases = cases[:args.cases]
    items = study_items(cfg, cases)
    commit = study_run.commit()
    ck, resumed = open_checkpoint(ap, args, out / f"mismatch-{args.which}.ckpt", cfg, run_commit=commit,
                                  key=lambda it: f"{it['case']['set']}-{it['case']['case']}-{it['case']['seed']}")
    log.info("%d case(s) (%s) on %d worker(s)%s", len(items), args.which, workers,
             f"; {resumed} from the checkpoint" if resumed else "")
    t0 = time.perf_counter()
    with ProgressBar("mismatch study", len(items), logger=log) as bar:
        results = run_points(run_case, items, workers=workers, progress=bar, checkpoint=ck)
    wall = time.perf_counter() - t0
    rows = []
    for c, res in zip(cases, results):
        if res.ok:
            rows.append(res.value)
        else:
            rows.append({**case_row(c), "status": "failed", "error": res.error or "unknown error",
                         "wall_s": res.seconds})
            log.warning("%s case %d failed: %s", c["set"], c["case"], res.error)
    df = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"runs": {}}
    ran = sorted(set(df["set"]))
    if (out / "cases.csv").exists() and args.which != "all":
        old = read_cases(out / "cases.csv")
        df = pd.concat([old[~old["set"].isin(ran)], df], ignore_index=True)
        if (out / "summary.json").exists():
            with open(out / "summary.json", encoding="utf-8") as fh:
                meta = json.load(fh).get("run", {"runs": {}})
            meta = {"runs": {k: v for k, v in (meta.get("runs") or {}).items() if k not in ran}}
    for set_name in ran:
        meta["runs"][set_name] = {"cases": int((df["set"] == set_name).sum()), "wall_s": wall, "workers": workers,
                                  "commit": commit, "finished": time.strftime("%Y-%m-%d %H:%M"),
                                  "limited_to_first": args.cases, "cases_from_checkpoint": resumed}
    df = ordered(df)
    write_csv(out / "cases.csv", df)
    build_report(df, cfg, out, meta)
    ck.remove()  # the outputs hold every case now
    print((out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
