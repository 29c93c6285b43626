"""The sensitivity sweep: jump angles, dθ/dk by AD and FD, branches, births/deaths, rod load.

For a sweep of any numeric parameter k (the subsidence d by default) :func:`compute_sensitivity`
computes, for every jump-angle branch θ_j(k) (:mod:`xh_dae.analysis.branches`):

* the jump angles, followed by continuity and named A, B, C, ... (at the parameter set's own
  value of k if it lies in the sweep — the letters of ``xh-report paper`` and of the paper's
  Fig 7 — else at the first sweep point);
* dθ_j/dk by automatic differentiation, from the implicit-function theorem on F_n(θ, k) = 0,
  dθ/dk = −(∂F_n/∂k)/(∂F_n/∂θ), with both partials from CasADi
  (:func:`xh_dae.analysis.jumps.jump_angles`);
* dθ_j/dk by central finite differences and the relative difference |AD − FD| / max(|AD|, |FD|)
  (:mod:`~xh_dae.analysis.sensitivity.fd`);
* every value of k where the number of jumps per revolution changes (births and deaths of
  branches): bracketed by multisection on the root count to 1e-10 relative and polished by
  Newton on the fold condition F_n = ∂F_n/∂θ = 0 (:func:`~xh_dae.analysis.branches.newton_fold`);
* the API 618 rod-load reversal (degrees of reversal, peak reverse load in % of the peak
  load) at every sweep point (:func:`xh_dae.physics.rodload.rod_load_sweep`, vectorised over
  the sweep);
* optionally a 2-D map over (k, k2): the jumps per revolution and one branch's angle
  (:func:`~xh_dae.analysis.sensitivity.map2d.compute_map2d`).

Two ways to run the sweep
-------------------------
*Vectorised* (the quasi-static default): all sweep values in a few NumPy/CasADi calls, no
cluster (a 1 000-point sweep takes a fraction of a second). *Per point* (``per_point=True``,
and the only way for models that are not vectorised, such as the DAE): a point function
(:mod:`~xh_dae.analysis.sensitivity.registry`) is called once per sweep value through
:class:`xh_dae.parallel.PointRunner`. A point that raises is recorded as failed and the rest
completes; births and deaths are then located by multisection on the point function's root count,
run through the same runner (for the DAE, whose counts come from integrations: 2 points per round
whatever the number of workers, to 1e-9 relative, and brackets within 1e-6 of each other merged,
as the count flickers with the integration error right at a fold).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from ...errors import ParameterError, UsageError
from ...parallel import PointRunner
from ...physics.rodload import rod_load_sweep
from ..branches import (
    analyse_branches,
    classify_events,
    flagged_intervals,
    fold_guess,
    locate_count_changes,
    merge_noisy_brackets,
    newton_fold,
    sweep_pair_angle,
    track_branches,
)
from ..jumps import jump_angles
from .assemble import assemble_points, flag_neighbour_switches
from .data import SensitivityData
from .fd import GRID, ROOT_XTOL, fd_sensitivity, relative_difference
from .map2d import compute_map2d, ref_index
from .ranges import (
    DEFAULT_N2,
    PYTHON_NAMES,
    ArgumentNames,
    check_param,
    default_range,
    format_value,
    pin_ties,
    sweep_scale,
    validate_values,
)
from .registry import ad_fd_target, check_model, point_function

log = logging.getLogger(__name__)

#: relative width of the count brackets of births/deaths (then polished by fold Newton)
EVENT_RTOL = 1e-10
#: for point models without a fold condition (the DAE, counts from integrations): the relative
#: width of the count brackets (about their noise band), and the distance below which brackets
#: are one event
EVENT_RTOL_INTEGRATED, EVENT_MERGE_RTOL = 1e-9, 1e-6
#: and the points per bracket and multisection round (trisection: 21 rounds of 2 runs from 5 % to 1e-9)
EVENT_SPLIT_INTEGRATED = 2


def _count_via_points(runner, count_point, base, param):
    """count_fn(values) for :func:`locate_count_changes` that evaluates points through ``runner``."""
    def count(x):
        items, pos = [], []
        out = np.full(len(x), -1, dtype=int)
        for i, v in enumerate(x):
            try:
                items.append(base.updated({param: float(v)}))
                pos.append(i)
            except ParameterError:
                pass
        for i, r in zip(pos, runner.map(count_point, items)):
            if r.ok:
                out[i] = len(np.asarray(r.value["theta"]).ravel())
        return out
    return count


def _vectorised_sweep(base, param: str, vals, ref: int, scale: float, timings: dict) -> dict:
    """The quasi-static sweep in a few vectorised calls (fields of :class:`SensitivityData`)."""
    t0 = time.perf_counter()
    j = jump_angles(base, vals, param, grid=GRID, xtol=ROOT_XTOL)
    timings["jumps_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    fd, h = fd_sensitivity(base, param, j, scale)
    timings["fd_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    ana = analyse_branches(base, vals, param, ref=ref, rtol=EVENT_RTOL, xtol=ROOT_XTOL, grid=GRID, jumps=j)
    timings["branches_events_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    rl = rod_load_sweep(base, param, vals)
    timings["rod_load_s"] = time.perf_counter() - t1
    return {"how": "vectorised", "runner": {"mode": "vectorised (this process, no cluster)", "workers": 1},
            "jumps": j, "fd": fd, "fd_step": h, "ok": np.ones(vals.size, dtype=bool), "errors": [None] * vals.size,
            "seconds": np.full(vals.size, np.nan), "branches": ana.branches, "events": ana.events, "ref": ref,
            "rod_load": rl, "near_switch": None, "switch_reason": [], "point_info": [], "flags_switches": False}


def _per_point_sweep(base, param: str, unit: str, vals, ref: int, scale: float, runner, fn, cfn, quasi: bool,
                     progress, timings: dict) -> dict:
    """The sweep one point at a time through ``runner`` (fields of :class:`SensitivityData`).

    ``quasi``: the points are the quasi-static model's, whose fold condition is known (births and
    deaths are polished by fold Newton, and counting is cheap: many points per round).
    """
    t0 = time.perf_counter()
    res = runner.map(fn, [base.updated({param: float(v)}) for v in vals], progress)
    timings["points_s"] = time.perf_counter() - t0
    j, extra = assemble_points(param, vals, res)
    ok, errors = extra["ok"], extra["errors"]
    near, reasons = extra["near_switch"], extra["switch_reason"]
    if extra["flags"]:
        flag_neighbour_switches(j, ok, extra["signatures"], near, reasons, param, unit)
    if not ok.any():
        raise ParameterError(f"every one of the {vals.size} sweep points failed; the first: {errors[0]}",
                             "run with -v for the traceback of a failed point")
    if not ok[ref]:
        ref = int(np.nonzero(ok)[0][0])
    t1 = time.perf_counter()
    branches = track_branches(j, ref=ref, valid=ok)
    idx = np.nonzero(ok)[0]
    fold = (lambda t0_, k0_: newton_fold(base, param, t0_, k0_)) if quasi else None
    # quasi-static counts are cheap (vectorised): many points per round; a DAE count is one
    # simulation: few per round, and as many whatever the workers, so that the result is too
    brackets = locate_count_changes(_count_via_points(runner, cfn, base, param), vals[idx], j.counts[idx],
                                    rtol=EVENT_RTOL if quasi else EVENT_RTOL_INTEGRATED,
                                    n_split=max(8, 2 * runner.n_workers) if quasi else EVENT_SPLIT_INTEGRATED,
                                    extra=flagged_intervals(branches, j.counts, ok),
                                    index=idx, guess=fold_guess(base, param, j, fold) if quasi else None)
    if not quasi:  # counts from integrations flicker at a fold: one change per cluster of brackets
        brackets = merge_noisy_brackets(brackets, EVENT_MERGE_RTOL, scale=1e-3 * float(np.ptp(vals)))
    events = classify_events(brackets, branches, vals, fold=fold, pair_angle=sweep_pair_angle(j))
    timings["branches_events_s"] = time.perf_counter() - t1
    n_bad = int((~ok).sum())
    if n_bad:
        log.warning("%d of %d sweep points failed (recorded in the CSV); first: %s", n_bad, vals.size,
                    next(e for e in errors if e))
    return {"how": "per point", "runner": runner.describe(), "jumps": j, "fd": extra["fd"], "fd_step": extra["h"],
            "ok": ok, "errors": errors, "seconds": extra["seconds"], "branches": branches, "events": events,
            "ref": ref, "rod_load": extra["rod_load"], "near_switch": near, "switch_reason": reasons,
            "point_info": extra["info"], "flags_switches": extra["flags"],
            **({"fd_resolution": extra["fd_resolution"]} if "fd_resolution" in extra else {})}


def compute_sensitivity(params, param: str = "subsidence", values=None, *, model: str = "quasi-static",
                        per_point: bool = False, point: Callable | None = None, count_point: Callable | None = None,
                        workers: int | None = None, scheduler=None, runner=None, progress=None,
                        param2: str | None = None, values2=None, branch: str = "A",
                        name_at: str = "nominal", range_text: str = "", model_options: dict | None = None,
                        names: ArgumentNames = PYTHON_NAMES) -> SensitivityData:
    """Compute the sensitivity sweep's numbers for a sweep of ``param`` (module doc).

    Parameters
    ----------
    params
        A validated :class:`~xh_dae.parameters.ParameterSet`.
    param
        The swept numeric parameter.
    values
        Sweep values (sorted here; default :func:`~xh_dae.analysis.sensitivity.ranges.default_range`).
    model
        A key of :data:`~xh_dae.analysis.sensitivity.registry.POINT_MODELS`: ``"quasi-static"``
        (vectorised unless ``per_point``) or ``"dae"`` (always point by point, with
        ``model_options``); any other name raises :class:`~xh_dae.errors.UsageError`.
    per_point
        Run the quasi-static model point by point through the parallel runner (the DAE's path)
        instead of vectorised.
    point, count_point
        A custom point function ``point(params) -> dict`` (implies per point), and the one used
        to count roots while locating births/deaths (default ``point``).
    workers, scheduler, runner
        Where per-point work runs (:class:`~xh_dae.parallel.PointRunner`); a given ``runner`` is
        used as is and not closed. Ignored for the vectorised sweep.
    progress
        ``progress(done, total)`` for the per-point sweep and the 2-D map rows.
    param2, values2
        Second parameter and its values for a 2-D map (``None``: no map).
    branch
        Letter of the branch whose angle the 2-D map shows.
    name_at
        ``"nominal"``: name the branches at the sweep value nearest the parameter set's own value
        (if inside the sweep); ``"first"``: at the first sweep point.
    range_text
        How the range was chosen (shown in the report).
    model_options
        Options of the point model (``model="dae"``: ``guide``, ``rod_modes``, ``cycles``,
        ``points_per_rev``, ``rtol``, ``atol``; see :func:`~xh_dae.analysis.sensitivity.dae_point.dae_point`).
    names
        How the caller names these arguments in error messages (default the keywords; the
        command line passes its options).

    Returns
    -------
    SensitivityData

    Raises
    ------
    ParameterError, UsageError
        Invalid sweep values, unknown/unsweepable parameter, unavailable model, bad model options.
    """
    t_all = time.perf_counter()
    spec = check_param(param, names.param, names)
    if param2 is not None:
        check_param(param2, names.param2, names)
        if param2 == param:
            raise UsageError(f"{names.given(names.param2, param2)} is the same as {names.param}",
                             "choose a different second parameter")
    if name_at not in ("nominal", "first"):
        raise UsageError(f"name_at={name_at!r} must be 'nominal' or 'first'")
    options = dict(model_options or {})
    if point is None:
        check_model(model, options, names)
    base, notes = pin_ties(params, [param] + ([param2] if param2 else []))
    if values is None:
        r, txt = default_range(base, param, names=names)
        values, range_text = r.values, range_text or txt
    vals = np.unique(np.asarray(values, dtype=float))
    validate_values(base, param, vals, names=names)
    if param2 is not None:
        if values2 is None:
            r2, txt2 = default_range(base, param2, DEFAULT_N2, names=names, label=names.values2)
            values2 = r2.values
            notes.append(f"Range of {param2}: {txt2}.")
        values2 = np.unique(np.asarray(values2, dtype=float))
        validate_values(base, param2, values2, names.values2, names=names)
        validate_values(base, param, vals, names.values2, param2, values2, names=names)
    scale = sweep_scale(vals)
    ref = ref_index(vals, float(base[param]), name_at)
    nominal_in = vals[0] <= float(base[param]) <= vals[-1]
    notes.append(f"Branches are named A, B, C, ... in order of crank angle from 0° at {param} = "
                 f"{format_value(vals[ref], spec.unit)}"
                 + (" (the sweep value nearest the parameter set's own value, so the letters are those of "
                    "xh-report paper and the paper's Fig 7)" if name_at == "nominal" and nominal_in
                    else " (the first sweep point)")
                 + "; each keeps its letter along the sweep, and branches born later take the next letters.")
    timings = {}
    vectorised = point is None and model == "quasi-static" and not per_point
    own_runner = runner is None and not vectorised
    if own_runner:
        runner = PointRunner(workers, scheduler)
    try:
        if vectorised:
            if workers is not None or scheduler is not None:
                log.info("the quasi-static sweep is vectorised and runs in this process; --workers/--scheduler "
                         "apply to per-point models (--model dae, --per-point)")
            fields = _vectorised_sweep(base, param, vals, ref, scale, timings)
        else:
            fn = point if point is not None else point_function(model, param, scale, **options)
            cfn = count_point if count_point is not None else \
                (point if point is not None else point_function(model, param, scale, fd=False, **options))
            fields = _per_point_sweep(base, param, spec.unit, vals, ref, scale, runner, fn, cfn,
                                      point is None and model == "quasi-static", progress, timings)
        # per-point models with a noisy FD (the DAE) report its resolution: smaller derivatives
        # cannot be checked to the target
        resolution = fields.pop("fd_resolution", None)
        j = fields["jumps"]
        floor = resolution / ad_fd_target(model) if resolution is not None else np.zeros(j.theta.size)
        data = SensitivityData(params=base, param=param, unit=spec.unit, values=vals, model=model,
                               rel=relative_difference(j.dtheta_dk, fields["fd"], floor), notes=notes,
                               timings=timings, range_text=range_text, model_options=options, rel_floor=floor,
                               **fields)
        if param2 is not None:
            t1 = time.perf_counter()
            data.map2d = compute_map2d(data, param2, values2, branch, runner=None if vectorised else runner,
                                       progress=progress, model=model, point=count_point or point,
                                       model_options=options, names=names)
            timings["map2d_s"] = time.perf_counter() - t1
    finally:
        if own_runner:
            runner.close()
    timings["total_s"] = time.perf_counter() - t_all
    return data
