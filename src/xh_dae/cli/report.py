"""``xh-report``: reports as self-contained HTML pages with PNG figures.

Subcommands:

``monitor``
    The monitoring view of an accelerometer record against crank angle (:mod:`xh_dae.reports.monitor`).

``paper``
    Reconstruct the paper's Figs 2(a–c) and 4–9 from the quasi-static model: ``fig*.png``,
    ``index.html`` (images embedded, opens offline), ``summary.json`` (every number shown) and
    ``params.toml`` (the resolved parameter set) in the output directory.

``trend``
    The subsidence of fitted records against time (``xh-fit --batch`` folders or ``fit.json``
    files), its robust weighted trend and the date it reaches the alarm and danger levels:
    ``trend.csv``, ``forecast.csv``, ``trend.png``, ``summary.json``, ``index.html``; exit 1 when a
    danger level is exceeded (:mod:`xh_dae.reports.trend`).

Adding a subcommand is one function decorated with :func:`subcommand`: it receives the
subparsers object, adds its parser and options, and sets ``handler`` (``args -> exit code``).
The shared options ``--json``, ``-v``, ``-q`` work before or after the subcommand name.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

from ..errors import DataError, UsageError
from ..io import prepare_output_dir
from . import common

log = logging.getLogger(__name__)

#: functions that register one subcommand each, in ``--help`` order
SUBCOMMANDS: list = []


def subcommand(register):
    """Decorator: add ``register(subparsers, shared)`` to :data:`SUBCOMMANDS`."""
    SUBCOMMANDS.append(register)
    return register


def _shared_options() -> argparse.ArgumentParser:
    """``--json``/``-v``/``-q`` for the subparsers, with suppressed defaults so that the values given
    before the subcommand name are not reset by the subparser."""
    sh = argparse.ArgumentParser(add_help=False)
    sh.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                    help="print one JSON object on stdout (everything else goes to stderr)")
    sh.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS, help="more log output")
    sh.add_argument("-q", "--quiet", action="count", default=argparse.SUPPRESS, help="less log output")
    return sh


def _metres_list(text: str) -> list[float]:
    try:
        vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers in metres, got {text!r}") from None
    if not vals:
        raise argparse.ArgumentTypeError("give at least one value, e.g. 5e-5,1e-4,1.5e-4")
    return vals


@subcommand
def _add_paper(sub, shared) -> None:
    from ..reports.paper import DEFAULT_SERIES, DEFAULT_SWEEP_MAX

    p = sub.add_parser(
        "paper", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=common.EXIT_CODE_EPILOG,
        help="reconstruct the paper's figures (Figs 2, 4-9) as PNGs + index.html + summary.json",
        description="Reconstruct the paper's Figs 2(a-c) and 4-9 from the quasi-static model and write them\n"
                    "as PNGs, a self-contained index.html (images embedded) and summary.json.")
    common.add_parameter_options(p)
    common.add_output_options(p)
    p.add_argument("--series", type=_metres_list, default=list(DEFAULT_SERIES), metavar="D1,D2,...",
                   help="subsidence values of the paper's series [m] "
                        f"(default {','.join(f'{d:g}' for d in DEFAULT_SERIES)})")
    p.add_argument("--sweep-max", type=float, default=DEFAULT_SWEEP_MAX, metavar="D",
                   help=f"Fig 8(b) sweeps the subsidence over [0, D] [m] (default {DEFAULT_SWEEP_MAX:g})")
    p.add_argument("--dpi", type=float, default=110.0, help="PNG resolution (default 110)")
    p.set_defaults(handler=_run_paper)


def _run_paper(args) -> int:
    from ..reports.paper import build_paper_report, compute_paper_data

    common.check_dpi(args.dpi, 110)
    if not args.sweep_max > 0:
        raise UsageError(f"--sweep-max {args.sweep_max:g} must be > 0 [m]", "for example --sweep-max 5e-4")
    if len(args.series) > 10:
        raise UsageError(f"--series has {len(args.series)} values", "give at most 10 subsidence values")
    params = common.resolve_parameters(args)
    if args.out is not None and Path(args.out).exists():
        prepare_output_dir(args.out, force=args.force)  # fail fast on a file or a non-empty directory
    t0 = time.perf_counter()
    data = compute_paper_data(params, series=args.series, sweep_max=args.sweep_max)
    command = " ".join(["xh-report", *(sys.argv[1:] if args.argv is None else args.argv)])
    report = build_paper_report(data, dpi=args.dpi, command=command)
    out = prepare_output_dir(args.out, prefix="paper", force=args.force)  # only once there is something to write
    summary = report.write(out)
    summary["wall_time_s"] = time.perf_counter() - t0
    log.info("wrote %d figures, index.html and summary.json to %s", len(report.images), out)
    base = data.base
    angles = ", ".join(f"{lab} {a:.2f}" for lab, a in
                       zip(base.letters, (j["angle_deg"] for j in summary["base"]["jumps"])))
    line = (f"paper: {len(summary['figures'])} figures; d = {base.subsidence * 1e3:g} mm: "
            f"{len(base.letters)} jumps per revolution at {angles or 'none'} deg; report in {out / 'index.html'}")
    common.emit(args, summary, line)
    return 0


@subcommand
def _add_sensitivity(sub, shared) -> None:
    from ..analysis.sensitivity import dae_point as sd
    from ..analysis.sensitivity import ranges as sens_ranges
    from ..analysis.sensitivity import registry as sens_registry

    p = sub.add_parser(
        "sensitivity", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="where the work runs:\n"
               "  The quasi-static sweep is vectorised over the parameter and runs in this process (no cluster);\n"
               "  --workers/--scheduler apply to per-point models (--model dae, --per-point): default a local\n"
               "  Dask cluster with one worker process per CPU; --workers 0 or 1 runs serially. Each DAE point is\n"
               "  one simulation with sensitivities and two for the finite differences (~0.5-2 s).\n\n"
               + common.EXIT_CODE_EPILOG,
        help="jump angles vs a swept parameter: branches, births/deaths, dθ/dk (AD vs FD), rod-load reversal",
        description="Sweep one numeric parameter (default: subsidence 0 to 0.5 mm) and report, for each jump-angle\n"
                    "branch, θ_j(k), dθ_j/dk by AD beside central finite differences, where branches are born or\n"
                    "die, and the API 618 rod-load reversal; optionally a 2-D map over a second parameter.\n"
                    "Writes index.html (self-contained), sensitivity.csv, PNGs, summary.json, params.toml.")
    common.add_parameter_options(p)
    common.add_output_options(p)
    p.add_argument("--param", default="subsidence", metavar="NAME",
                   help="numeric parameter to sweep (default subsidence)")
    p.add_argument("--range", dest="sweep_range", default=None, metavar="LO:HI:N",
                   help=f"sweep values [SI] (default: 0:5e-4:{sens_ranges.DEFAULT_N} for subsidence, else ±50%% of "
                        f"the nominal value with {sens_ranges.DEFAULT_N} points, narrowed to stay valid)")
    p.add_argument("--model", choices=sens_registry.MODELS, default="quasi-static",
                   help="model (default quasi-static; dae: the CasADi/IDAS DAE with a Rayleigh-Ritz rod, "
                        "derivatives by IDAS forward sensitivities)")
    g = p.add_argument_group("DAE model (--model dae)")
    g.add_argument("--guide", choices=sd.GUIDES, default=None,
                   help=f"contact: lower and upper guide with clearance, jump angles = lift-offs; bilateral: "
                        f"y3 = -d held (the paper's model), jump angles = sign changes of F_n "
                        f"(default {sd.DEFAULT_GUIDE})")
    g.add_argument("--rod-modes", type=int, default=None, metavar="N",
                   help=f"Rayleigh-Ritz functions of the piston rod, 0 = static rod (default {sd.DEFAULT_ROD_MODES})")
    g.add_argument("--cycles", type=int, default=None, metavar="N",
                   help=f"revolutions simulated per point, the last one analysed, >= 2 (default {sd.DEFAULT_CYCLES})")
    g.add_argument("--points-per-rev", type=int, default=None, metavar="N",
                   help=f"output points on the analysed revolution (default {sd.DEFAULT_POINTS_PER_REV})")
    p.add_argument("--param2", default=None, metavar="NAME", help="second parameter of a 2-D map")
    p.add_argument("--range2", default=None, metavar="LO:HI:N",
                   help=f"values of --param2 [SI] (default ±50%% of its nominal value, {sens_ranges.DEFAULT_N2} "
                        "points)")
    p.add_argument("--branch", default=None, metavar="LETTER",
                   help="branch whose angle the 2-D map shows (default A)")
    p.add_argument("--name-at", choices=("nominal", "first"), default="nominal",
                   help="name branches A, B, ... at the parameter set's own value (default; the letters of "
                        "xh-report paper) or at the first sweep point")
    p.add_argument("--per-point", action="store_true",
                   help="evaluate the quasi-static model one sweep point at a time through the parallel runner "
                        "(the path the DAE takes; slower, for checking)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of a local Dask cluster for per-point work (0 or 1: serial; "
                        "default: one per CPU)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="use an existing Dask cluster (e.g. tcp://host:8786) for per-point work")
    p.add_argument("--dpi", type=float, default=110.0, help="PNG resolution (default 110)")
    p.set_defaults(handler=_run_sensitivity)


def _run_sensitivity(args) -> int:
    from ..analysis.sensitivity import compute_sensitivity
    from ..progress import ProgressBar
    from ..reports.sensitivity import build_sensitivity_report
    from .sensitivity_options import CLI_NAMES, check_sensitivity_options

    opts = check_sensitivity_options(args)
    params = common.resolve_parameters(args)
    if args.out is not None and Path(args.out).exists():
        prepare_output_dir(args.out, force=args.force)  # fail fast on a file or a non-empty directory
    t0 = time.perf_counter()
    with ProgressBar("sensitivity points", 1) as bar:
        try:
            data = compute_sensitivity(
                params, args.param, None if opts.sweep is None else opts.sweep.values, model=args.model,
                per_point=args.per_point, workers=args.workers, scheduler=args.scheduler, progress=bar,
                param2=args.param2, values2=None if opts.sweep2 is None else opts.sweep2.values,
                branch=args.branch or "A", name_at=args.name_at, range_text=opts.range_text,
                model_options=opts.model_options, names=CLI_NAMES)
        except ConnectionError as e:
            raise UsageError(str(e), "check --scheduler ADDRESS (tcp://host:port), or leave it out") from None
    command = " ".join(["xh-report", *(sys.argv[1:] if args.argv is None else args.argv)])
    report = build_sensitivity_report(data, dpi=args.dpi, command=command)
    out = prepare_output_dir(args.out, prefix="sensitivity", force=args.force)
    summary = report.write(out)
    summary["wall_time_s"] = time.perf_counter() - t0
    log.info("wrote %d figures, sensitivity.csv, summary.json and index.html to %s", len(report.images), out)
    events = "; ".join(f"{e.kind} of {'/'.join(e.branches) or '?'} at {args.param} = {e.value:.10g}" for e in data.events)
    mx = summary["ad_vs_fd"]
    rel = f"{mx['max']:.2e}" if mx["max"] is not None and math.isfinite(mx["max"]) else "n/a"
    line = (f"sensitivity: {args.param} {data.values[0]:g}..{data.values[-1]:g} ({data.values.size} points): "
            f"{len(data.branches)} branches ({', '.join(b.letter for b in data.branches)}); "
            f"{events or 'no births or deaths'}; AD vs FD max rel diff {rel} (target {mx['target']:g}); "
            f"report in {out / 'index.html'}")
    common.emit(args, summary, line)
    if summary["points"]["failed"]:
        log.warning("%d sweep points failed (status 'failed' in sensitivity.csv)", summary["points"]["failed"])
        return 1
    if not mx["met"]:
        log.warning("AD vs FD relative difference %s exceeds the target %g", rel, mx["target"])
        return 1
    return 0


@subcommand
def _add_monitor(sub, shared) -> None:
    p = sub.add_parser(
        "monitor", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=common.EXIT_CODE_EPILOG,
        help="monitoring view of a record: acceleration vs crank angle, pressure, rod load, impacts, 36 segments",
        description="The monitoring view of an accelerometer record: every revolution and their mean against crank\n"
                    "angle with the cylinder pressure and the combined rod load; the quasi-static jump angles, the\n"
                    "DAE's lift-offs and impacts (for the fitted parameters with --fit) and the impacts detected in\n"
                    "the signal; a 36 x 10 deg segment table (segments.csv) with optional limits; the API 618\n"
                    "reversal. Writes index.html (self-contained), PNGs, CSVs, summary.json and params.toml.")
    p.add_argument("data", metavar="FILE.csv", help="the record (the columns xh-fit reads)")
    p.add_argument("--fit", default=None, metavar="DIR/fit.json",
                   help="an xh-fit result: the model uses its estimates, a record without a crank-angle column its "
                        "phase (then --params is not used: the fit's parameters are)")
    common.add_parameter_options(p)
    common.add_pressure_options(p)
    common.add_output_options(p)
    common.add_record_column_options(p)
    p.add_argument("--phase", type=float, default=None, metavar="DEG",
                   help="crank angle at the first sample [deg] for a record without a crank-angle column "
                        "(default: the fit's phase with --fit, else 0)")
    p.add_argument("--segment-limits", default=None, metavar="FILE.csv",
                   help="peak limits per 10 deg segment: columns 'segment' (0-35) and '<channel> limit [m/s^2]' "
                        "(or [g]); empty cell = no limit")
    p.add_argument("--impact-channel", default=None, metavar="NAME",
                   help="channel the impacts are detected in (default a_y3)")
    p.add_argument("--impact-threshold", type=float, default=None, metavar="A",
                   help="envelope threshold of the impact detection [m/s^2] (default: max(10 noise sigma, "
                        "0.05 x the largest pulse))")
    p.add_argument("--rod-modes", type=int, default=None, metavar="N",
                   help="rod functions of the DAE (default: the fit's, else 4)")
    p.add_argument("--dpi", type=float, default=150.0, help="PNG resolution (default 150)")
    p.set_defaults(handler=_run_monitor)


def _run_monitor(args) -> int:
    from ..analysis.monitor import compute_monitor
    from ..analysis.segments import read_segment_limits
    from ..estimation.dataset import channel_label, load_dataset, parse_channel_map
    from ..physics.kinematics import crank_speed
    from ..reports.fit_file import load_fit_file
    from ..reports.monitor import build_monitor_report

    common.check_dpi(args.dpi, 150)
    if args.impact_threshold is not None and not args.impact_threshold > 0:
        raise UsageError(f"--impact-threshold {args.impact_threshold:g} must be > 0 [m/s^2]",
                         "leave it out for the default, or give e.g. --impact-threshold 20")
    if args.rod_modes is not None and args.rod_modes < 0:
        raise UsageError(f"--rod-modes {args.rod_modes} must be >= 0", "use e.g. --rod-modes 4")
    fit = None
    if args.fit is not None:
        if args.params != "default":
            raise UsageError("--params with --fit: the fit's own parameter set is the model's",
                             "leave out --params (use --set KEY=VALUE to change a parameter)")
        from ..parameters import parse_assignment

        card = None
        if args.pressure_card is not None:
            card = common.apply_pressure_card(args, common.resolve_parameters(args))["pressure_card"]
        fit = load_fit_file(args.fit, dict(parse_assignment(s) for s in args.overrides), card)
        params = fit.params
    else:
        params = common.apply_pressure_card(args, common.resolve_parameters(args))
    protect = tuple(Path(x) for x in (args.data, args.fit, args.segment_limits, args.pressure_card) if x)
    if args.out is not None and Path(args.out).exists():
        prepare_output_dir(args.out, force=args.force)  # fail fast on a file or a non-empty directory
    t0 = time.perf_counter()
    data = load_dataset(args.data, period=2 * math.pi / crank_speed(params), time_col=args.time_col,
                        channels=parse_channel_map(args.channel), accel_units=args.accel_units)
    for w in data.warnings:
        log.warning("%s", w)
    if args.phase is not None and data.crank_angle is not None:
        raise UsageError("--phase applies to a record without a crank-angle column; this one has one",
                         "leave out --phase (the record's crank angles are used)")
    limits = read_segment_limits(args.segment_limits, data.channel_names) if args.segment_limits else None
    mon = compute_monitor(data, params, fit=fit, phase=None if args.phase is None else math.radians(args.phase),
                          limits=limits, threshold=args.impact_threshold, rod_modes=args.rod_modes,
                          impact_channel=None if args.impact_channel is None else channel_label(args.impact_channel))
    command = " ".join(["xh-report", *(sys.argv[1:] if args.argv is None else args.argv)])
    report = build_monitor_report(mon, dpi=args.dpi, command=command)
    out = prepare_output_dir(args.out, prefix="monitor", force=args.force)
    names = [*report.images, *report.tables, "params.toml", "summary.json", "index.html"]
    clash = [str(p) for p in protect if p.exists() and any(p.resolve() == (out / n).resolve() for n in names)]
    if clash:
        raise UsageError(f"refusing to overwrite the input file {clash[0]}", "choose another --out folder")
    summary = report.write(out)
    summary["wall_time_s"] = time.perf_counter() - t0
    d = mon.detected
    worst = summary["detected_impacts"]["max_abs_difference_deg"]
    line = (f"monitor: {mon.angles.revolutions} revolutions; {len(d)} impacts detected in {d.channel}"
            + (f" (largest |detected - model| {worst:.2f} deg)" if worst is not None else "")
            + f"; DAE impacts at {', '.join(f'{a:.1f}' for a in mon.events.all_impact_angles_deg) or 'none'} deg; "
            f"reversal {mon.reversal.reversal_deg:.1f} deg, {mon.reversal.peak_reverse_percent:.0f} %"
            + (f"; {summary['exceedances']} segment exceedances" if mon.limits else "")
            + f"; report in {out / 'index.html'}")
    common.emit(args, summary, line)
    return 0


@subcommand
def _add_trend(sub, shared) -> None:
    from ..reports.trend import DEFAULT_HORIZON, DAY

    p = sub.add_parser(
        "trend", parents=[shared], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="record times (--timestamp-from):\n"
               "  auto            fleet.csv 'timestamp [UTC]', else fit.json dataset.timestamp, else the data file's\n"
               "                  'timestamp [UTC]' (or 'timestamp') column (xh-synth --timestamp writes them)\n"
               "  fleet[:COLUMN]  a column of fleet.csv;  column[:NAME]  the data file's column, first row\n"
               "  name[:REGEX]    the data file's name (group 'ts', else group 1, else the match; default: basic or\n"
               "                  extended ISO 8601, e.g. 20260115T080000Z or 2026-01-15)\n"
               "series (--group-by): none, dir (one per input), name:REGEX (group 'group'), fleet:COLUMN, column:NAME\n\n"
               "exit codes:\n  0  success, no danger level exceeded\n"
               "  1  a danger level is exceeded: the latest fit of a series is at or above it\n"
               "  2  usage or parameter error\n"
               "  3  bad input (not a fit folder, no timestamp found, a regex that does not parse, no fit with an "
               "estimate)",
        help="subsidence of many fits against time: robust weighted trend, forecast of the alarm/danger dates",
        description="Plot the fitted subsidence d of many records (xh-fit --batch output folders, xh-fit folders or\n"
                    "fit.json files) against the record time, fit a robust weighted linear trend and forecast the\n"
                    "date it reaches the alarm and danger levels, with 95 % intervals. Writes trend.csv,\n"
                    "forecast.csv, trend.png, summary.json and a self-contained index.html.")
    p.add_argument("inputs", nargs="+", metavar="DIR|fit.json", help="xh-fit --batch output folders or fit.json files")
    common.add_parameter_options(p)
    common.add_output_options(p)
    p.add_argument("--timestamp-from", default="auto", metavar="SOURCE",
                   help="where each record's time comes from: auto (default), fleet[:COLUMN], column[:NAME], "
                        "name[:REGEX] (see below)")
    p.add_argument("--group-by", default="none", metavar="SOURCE",
                   help="one series per machine/throw: none (default), dir, name:REGEX, fleet:COLUMN, column:NAME")
    p.add_argument("--alarm", type=float, default=None, metavar="M",
                   help="alarm level of d [m] (default: subsidence_alarm of the parameter set)")
    p.add_argument("--danger", type=float, default=None, metavar="M",
                   help="danger level of d [m] (default: subsidence_danger of the parameter set)")
    p.add_argument("--horizon", type=float, default=DEFAULT_HORIZON / DAY, metavar="DAYS",
                   help=f"forecast horizon after the latest record [days] (default {DEFAULT_HORIZON / DAY:g})")
    p.add_argument("--no-robust", action="store_true",
                   help="plain weighted least squares (no Huber down-weighting of outliers)")
    p.add_argument("--dpi", type=float, default=120.0, help="PNG resolution (default 120)")
    p.set_defaults(handler=_run_trend)


def _run_trend(args) -> int:
    from ..estimation.series import GROUP_SOURCES, TIMESTAMP_SOURCES, parse_source, read_points, resolve
    from ..reports.trend import DAY, build_trend_report, compute_trend

    common.check_dpi(args.dpi, 120)
    if not (math.isfinite(args.horizon) and args.horizon > 0):
        raise UsageError(f"--horizon {args.horizon:g} must be a positive number of days", "e.g. --horizon 365")
    ts_src = parse_source(args.timestamp_from, "--timestamp-from", TIMESTAMP_SOURCES)
    grp_src = parse_source(args.group_by, "--group-by", GROUP_SOURCES)
    params = common.resolve_parameters(args)
    levels, sources = {}, {}
    for name, given in (("alarm", args.alarm), ("danger", args.danger)):
        if given is not None and not (math.isfinite(given) and given > 0):
            raise UsageError(f"--{name} {given:g} must be a positive subsidence [m]", f"e.g. --{name} 3e-4")
        levels[name] = given if given is not None else params.get(f"subsidence_{name}")
        sources[name] = f"--{name}" if given is not None else f"parameter set {params.name!r}"
    if levels["alarm"] is not None and levels["danger"] is not None and not levels["alarm"] < levels["danger"]:
        raise UsageError(f"the alarm level {levels['alarm']:g} m must be below the danger level {levels['danger']:g} m",
                         "give --alarm smaller than --danger")
    if args.out is not None and Path(args.out).exists():
        prepare_output_dir(args.out, force=args.force)  # fail fast on a file or a non-empty directory
    points = resolve(read_points(args.inputs), ts_src, grp_src)
    if not any(p.has_estimate and p.status == "ok" for p in points):
        raise DataError(f"none of the {len(points)} fits has a converged, identifiable estimate of the subsidence "
                        "(status ok)", "check fleet.csv's status column; refit the records that failed")
    data = compute_trend(points, levels, sources, horizon=args.horizon * DAY, robust=not args.no_robust,
                         inputs=args.inputs, timestamp_from=args.timestamp_from, group_by=args.group_by)
    command = " ".join(["xh-report", *(sys.argv[1:] if args.argv is None else args.argv)])
    report = build_trend_report(data, dpi=args.dpi, command=command)
    out = prepare_output_dir(args.out, prefix="trend", force=args.force)
    inputs = [Path(p.source.split(" row ")[0]) for p in points]
    summary = report.write(out, protect=tuple(dict.fromkeys(inputs)))
    log.info("wrote trend.csv, forecast.csv, trend.png, summary.json and index.html to %s", out)
    parts = [f"{r['series'] or 'all'} {r['level']}: {r['text']}" for r in summary["forecasts"]]
    line = (f"trend: {summary['fits_used']} of {summary['fits']} fits in {len(data.series)} series; "
            + ("; ".join(parts) or "no level set") + f"; report in {out / 'index.html'}")
    common.emit(args, summary, line)
    if data.danger_exceeded:
        log.warning("danger level exceeded: %s", ", ".join(data.danger_exceeded))
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``xh-report`` parser with one subparser per entry of :data:`SUBCOMMANDS`."""
    p = common.base_parser("xh-report", "Reports of xh-dae as self-contained HTML pages with PNG figures.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    shared = _shared_options()
    for register in SUBCOMMANDS:
        register(sub, shared)
    return p


def main(argv=None) -> int:
    """Entry point of ``xh-report``; returns the exit code."""
    parser = build_parser()
    parser.set_defaults(argv=None if argv is None else list(argv))
    return common.run(lambda args: args.handler(args), parser, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
