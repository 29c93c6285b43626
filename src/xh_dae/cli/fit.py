"""``xh-fit``: infer subsidence, mass and rod stiffness from crosshead accelerations.

Reads an accelerometer CSV (``time [s]``, ``a_y3 [m/s^2]`` and/or ``a3 [m/s^2]``, optionally
``crank angle [deg]``; see :mod:`xh_dae.estimation.dataset`), fits the contact-guide DAE by
nonlinear least squares (:mod:`xh_dae.estimation`) and writes into the output directory (a
fresh ``./xh_out/fit-<time>/`` by default):

* ``fit.json`` — estimates with standard errors and 95 % intervals, correlations,
  identifiability diagnostics, residual RMS, evaluations, wall time, the resolved configuration
  and the data file's SHA-256;
* ``fit.png`` — measured vs fitted over crank angle, residuals below;
* ``residuals.png`` — the residual against crank angle with its RMS per 10° segment
  (``model_adequacy`` in ``fit.json`` says where the misfit lies, by band and by segment).

Long records: only a window is fitted, ``--revolutions N|all`` revolutions (default 2; a shorter
record whole) from ``--start-revolution K`` (counted from 0), so memory and time do not grow with
the record; a record longer than the window also gets the revolution-to-revolution spread of the
estimates (``--spread BLOCKS``, default 8 blocks of ``--block-revolutions`` 1), in
``fit.json["d_spread"]`` and a panel of ``fit.png`` (:mod:`xh_dae.estimation.spread`).

Keyphasor and measured pressure: ``--keyphasor COL`` (``--keyphasor-angle DEG``) takes the crank
angle of every sample and the speed of every revolution from a once-per-revolution pulse column
(:mod:`xh_dae.estimation.keyphasor`); the model is then driven by that measured angle. ``--pressure
COL`` (``--pressure-crank-end COL``, ``--pressure-units``) drives the gas force by the measured
cylinder pressures, as the window's pressure card (:mod:`xh_dae.estimation.measured`). Single
files only (not ``--batch``).

A summary table goes to stdout (``--json``: one JSON object). Exit codes: 0 the estimate can be
trusted — converged, identifiable, and either explaining the data to the noise level or, with a
model-adequacy warning on stderr and in ``fit.json`` (``model_adequacy``), confirmed against
its rod-preload valley (no neighbouring minimum along d·E·I = const is lower,
:mod:`xh_dae.estimation.valley`); 1 not converged (including a fit above ``--chi2-max`` whose
minimum was not confirmed: a wrong basin is possible) or unidentifiable; 2 usage, 3 bad data,
4 solver failure.

Nuisance parameters fitted by default beside d, m3 and E·I: the phase (without a crank-angle
column), a bias and a gain per channel (``--no-bias``, ``--no-gain``; the gains carry a Gaussian
prior around 1 of standard deviation ``--gain-sigma``, default 0.05), the guide contact's
restitution, clearance and stiffness (``--contact fixed`` holds them) and the crosshead's vertical mass
(``--crosshead-mass tied`` holds it at the parameter set's value).

Intervals: ``--ci sandwich`` (default) gives 95 % intervals from the Newey–West covariance,
which stays honest when the residual is correlated model error; ``--ci linear`` the linearised
intervals for white noise, ``--ci profile`` profile-likelihood intervals of the target
parameters (:mod:`xh_dae.estimation.profile`).

Workers: a single fit runs its finite differences, its initialisation's scans and its valley
walk's neighbour fits on one Dask worker process per CPU (``--workers N``, default
``$XH_DAE_WORKERS`` if set; ``0``/``1`` in this process): the same fit to the bit, faster
(:mod:`xh_dae.estimation.local`).

Batch (a fleet): ``xh-fit --batch 'DIR/*.csv' --out OUT`` fits every matching file with the
same options, one fit per Dask task (:mod:`xh_dae.estimation.batch`; ``--workers N`` worker
processes, default one per CPU, ``0``/``1`` serially; ``--scheduler ADDRESS`` an existing
cluster), with a progress bar on stderr. A bad file does not stop the batch. Writes
``fleet.csv`` (one row per file: status, estimates, standard errors, intervals, χ², wall time,
error), ``fleet.png`` (d with its interval per file), ``fleet.json`` and ``<file>/fit.json``
(``fit.png``). With ``--out`` every finished fit is kept in ``OUT/fleet.ckpt`` until the outputs
are written: ``--resume`` continues a stopped batch (only the files not fitted yet, same
configuration), ``--restart`` discards its fits, and a plain rerun over it is refused (exit 2).
Exit codes of a batch: 0 every file converged and identifiable, 1 any file
did not (not converged, unidentifiable, bad data, solver failure, failed task), 2 usage (also a
stopped batch's checkpoint without ``--resume``/``--restart``, or one of another configuration),
3 no file matches the pattern.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from pathlib import Path

from ..errors import DataError, SolverError, UsageError
from ..io import prepare_output_dir, save_figure, write_json
from ..parallel import default_workers
from . import common

log = logging.getLogger(__name__)


def build_parser():
    p = common.base_parser(
        "xh-fit",
        "Estimate crosshead subsidence, reciprocating mass and piston-rod bending stiffness from a\n"
        "crosshead accelerometer CSV by fitting the contact-guide DAE (nonlinear least squares).\n"
        "Example: xh-fit data/samples/accel_default.csv\n"
        "Fleet:   xh-fit --batch 'data/fleet/*.csv' --out fleet_fits --workers 2")
    p.add_argument("data", metavar="DATA.csv", nargs="?", default=None,
                   help="accelerometer CSV file (header row, comma-separated); omit with --batch")
    b = p.add_argument_group("batch (a fleet of files)")
    b.add_argument("--batch", default=None, metavar="PATTERN",
                   help="fit every file matching this glob pattern (quote it; ** recurses), e.g. "
                        "'data/fleet/*.csv'; writes fleet.csv, fleet.png, fleet.json and one folder per file")
    b.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --batch: run the fits on an existing Dask cluster (tcp://host:8786)")
    b.add_argument("--resume", action="store_true",
                   help="with --batch --out DIR: continue a stopped batch from DIR/fleet.ckpt (the fits it "
                        "finished are kept; only the other files are fitted)")
    b.add_argument("--restart", action="store_true",
                   help="with --batch --out DIR: discard a stopped batch's DIR/fleet.ckpt and fit every file")
    common.add_parameter_options(p)
    common.add_output_options(p)
    g = common.add_record_column_options(p)
    g.add_argument("--channels", default=None, metavar="NAME,NAME",
                   help="fit only these model channels (e.g. a_y3); default: every channel found")
    _add_measured_options(p)
    w = p.add_argument_group("window and spread (long records)")
    w.add_argument("--revolutions", default=None, metavar="N|all",
                   help="revolutions of the record fitted (crank period from the parameter set's speed; "
                        "default 2, a shorter record whole; 'all': the whole record, memory and time grow "
                        "with it)")
    w.add_argument("--start-revolution", type=int, default=None, metavar="K",
                   help="revolutions skipped before the fitted window, counted from 0 (default 0: the "
                        "window starts at the first sample; with --keyphasor revolutions run from pulse to "
                        "pulse and the default is 2 when the record holds 2 more and 1 after the window)")
    w.add_argument("--spread", type=int, default=None, metavar="BLOCKS",
                   help="re-fit up to BLOCKS blocks of revolutions spread over the record, warm-started at "
                        "the estimate, and report the revolution-to-revolution spread of d in fit.json "
                        "(d_spread) and fit.png; default 8 when the record is longer than the window, "
                        "0 (off) when the window is the whole record or the record has a keyphasor (the "
                        "blocks are folded at constant speed); costs about 4 simulations of all "
                        "blocks together (a Gauss-Newton step per block), about a quarter of the fit")
    w.add_argument("--block-revolutions", type=int, default=1, metavar="B",
                   help="revolutions per block of --spread (default 1)")
    f = p.add_argument_group("fit")
    f.add_argument("--fit", dest="fit_names", default=None, metavar="NAME,NAME",
                   help="parameters to estimate (default subsidence,reciprocating_mass,"
                        "rod_bending_stiffness); any numeric model parameter")
    f.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="search bounds (SI units); default: the parameter set's [bounds]; repeatable")
    f.add_argument("--bias", action=argparse.BooleanOptionalAction, default=True,
                   help="estimate a constant sensor bias per channel (default: yes; accelerometers carry an "
                        "offset)")
    f.add_argument("--gain", action=argparse.BooleanOptionalAction, default=True,
                   help="estimate the sensor gain per channel (default: yes; a sensitivity is known to a few "
                        "per cent)")
    f.add_argument("--gain-sigma", dest="gain_sigma", type=_gain_sigma, default=None, metavar="S",
                   help="standard deviation of the gains' Gaussian prior around 1 (default 0.05: API 670's "
                        "+-5 %% sensitivity tolerance at 20-30 C; smaller for a sensor calibrated on site, up to 0.2 "
                        "for one hot and calibrated only at room temperature; 1e-4 ... 1); 'none': no prior, "
                        "the data alone fix the gains. With a robust --loss the prior rows are robustified "
                        "too (beyond F_SCALE standard deviations)")
    f.add_argument("--contact", choices=("fit", "fixed"), default="fit",
                   help="fit: estimate the guide contact's restitution, clearance and stiffness as nuisance parameters "
                        "(default; they are never known for a real machine and bias the estimates when held "
                        "wrong); fixed: hold them at the parameter set's values")
    f.add_argument("--crosshead-mass", dest="crosshead_mass", choices=("fit", "tied"), default="fit",
                   help="fit: estimate the crosshead's vertical mass apart from the reciprocating mass as a "
                        "nuisance parameter (default; the piston and rod do not move with the crosshead "
                        "vertically); tied: hold it at the parameter set's value (crosshead_mass, by default "
                        "tied to reciprocating_mass)")
    f.add_argument("--loss", default="linear", choices=("linear", "soft_l1", "huber", "cauchy", "arctan"),
                   help="robust loss for outliers (default linear = least squares)")
    f.add_argument("--f-scale", type=float, default=3.0, metavar="K",
                   help="outlier threshold of a robust loss in noise standard deviations (default 3)")
    f.add_argument("--jacobian", default="fd", choices=("fd", "sensitivities"),
                   help="fd: forward differences (default, measured faster); sensitivities: IDAS "
                        "forward sensitivities")
    f.add_argument("--workers", type=int, default=None, metavar="N",
                   help="single file: run the fit's finite differences, scans and valley fits on N Dask "
                        "worker processes, the same fit faster (default: $XH_DAE_WORKERS if set, else one "
                        "per CPU; 0 or 1: in this process); --batch: N worker processes, one fit each at a "
                        "time (default: one per CPU; 0 or 1: serially)")
    f.add_argument("--ci", default="sandwich", choices=("sandwich", "linear", "profile"),
                   help="95 %% intervals: sandwich (covariance robust to model error and correlated "
                        "residuals, default), linear (linearised covariance, white noise) or profile "
                        "(profile likelihood: re-fits along each parameter; see the docs)")
    f.add_argument("--model-error", type=float, default=None, metavar="KAPPA",
                   help="widen the sandwich/linear intervals of a fit with reduced chi^2 above 1 by the bias "
                        "its excess misfit can cause: KAPPA times the Cauchy-Schwarz bound, added in "
                        "quadrature (default: the value calibrated on the mismatch study; 0: off)")
    f.add_argument("--chi2-max", type=float, default=1.10, metavar="X",
                   help="a fit whose reduced chi^2 exceeds X does not explain the data to the noise level: "
                        "a model-adequacy warning (exit 0) when no neighbouring minimum along the rod-preload "
                        "valley is lower (the minimum is confirmed), else not "
                        "converged (exit 1; default 1.10)")
    f.add_argument("--max-evaluations", type=int, default=60, metavar="N",
                   help="function evaluations of the final least-squares fit (default 60)")
    f.add_argument("--secant", type=int, default=0, metavar="K",
                   help="Broyden-updated Jacobians between two computed ones in the least-squares fits (each "
                        "computed one costs a simulation per physical parameter): 3 takes about 30 %% fewer "
                        "simulations, but a model-error minimum may go unconfirmed (exit 1); default 0, every "
                        "one computed")
    f.add_argument("--no-init", action="store_true",
                   help="skip the robust initialisation (start the fit from the parameter values)")
    f.add_argument("--scan", default="7x4", metavar="NLOADxNMASS",
                   help="initialisation scan grid: rod preload x mass points (default 7x4; a "
                        "thorough 21x11 pass follows automatically if no start explains the data)")
    m = p.add_argument_group("model")
    m.add_argument("--rod-modes", type=int, default=4, metavar="N",
                   help="Rayleigh-Ritz functions of the piston rod (default 4)")
    m.add_argument("--rtol", type=float, default=1e-8,
                   help="IDAS relative tolerance of the fit (default 1e-8, scaled absolute tolerances)")
    m.add_argument("--warmup", type=int, default=1, metavar="N",
                   help="warm-up revolutions before the fitted one (default 1; lengthened "
                        "automatically if the model is not yet periodic)")
    m.add_argument("--interpreted", action="store_true", help="do not compile the model to C")
    p.add_argument("--no-plots", action="store_true", help="skip fit.png")
    return p


def _add_measured_options(p) -> None:
    """Keyphasor and measured cylinder pressure columns (``--keyphasor``, ``--pressure``)."""
    from ..physics.pressure_card import UNITS

    g = p.add_argument_group("keyphasor and measured cylinder pressure")
    g.add_argument("--keyphasor", default=None, metavar="COL",
                   help="column of the once-per-revolution keyphasor pulse: the crank angle of every sample "
                        "and the speed of every revolution from its rising edges (mid-range threshold); the "
                        "model is driven by that measured crank angle")
    g.add_argument("--keyphasor-angle", type=float, default=None, metavar="DEG",
                   help="crank angle at a rising edge of the keyphasor [deg] (default 0: head-end dead centre)")
    g.add_argument("--pressure", default=None, metavar="COL",
                   help="column of the measured head-end cylinder pressure (absolute): drives the model's gas "
                        "force (the window's ensemble over its revolutions in crank angle); needs the crank "
                        "angle (--keyphasor or a 'crank angle [deg]' column)")
    g.add_argument("--pressure-crank-end", default=None, metavar="COL",
                   help="column of the measured crank-end pressure (double-acting sets), with --pressure")
    g.add_argument("--pressure-units", default=None, choices=tuple(UNITS),
                   help="unit of the pressure columns (absolute); default: the unit in their names "
                        "('p_head [bar]')")


def _measured(args) -> dict:
    """load_dataset keywords of --keyphasor / --pressure (option errors -> UsageError)."""
    if args.keyphasor_angle is not None and args.keyphasor is None:
        raise UsageError("--keyphasor-angle needs --keyphasor", "give the pulse column: --keyphasor COL")
    if args.pressure is None and (args.pressure_crank_end is not None or args.pressure_units is not None):
        raise UsageError("--pressure-crank-end and --pressure-units need --pressure",
                         "give the head-end pressure column: --pressure COL")
    angle = 0.0 if args.keyphasor_angle is None else args.keyphasor_angle
    if not math.isfinite(angle):
        raise UsageError(f"--keyphasor-angle {angle} is not a number", "give degrees, e.g. --keyphasor-angle 0")
    if args.batch is not None and (args.keyphasor or args.pressure):
        raise UsageError("--keyphasor and --pressure apply to a single file", "fit the files one by one")
    return {"keyphasor": args.keyphasor, "keyphasor_angle": math.radians(angle), "pressure": args.pressure,
            "pressure_crank_end": args.pressure_crank_end, "pressure_units": args.pressure_units}


def _scan(text: str) -> tuple[int, int]:
    try:
        a, b = (int(x) for x in text.lower().split("x"))
        if a < 1 or b < 1:
            raise ValueError
        return a, b
    except ValueError:
        raise UsageError(f"--scan {text!r} is not NLOADxNMASS", "for example --scan 7x4") from None


def _gain_sigma(text: str) -> float:
    """``--gain-sigma S``: a standard deviation in
    :data:`~xh_dae.estimation.parameters.GAIN_SIGMA_RANGE`, or ``none`` (no prior: returned as inf)."""
    from ..estimation.parameters import GAIN_SIGMA_RANGE, check_gain_sigma

    if text.strip().lower() == "none":
        return math.inf
    lo, hi = GAIN_SIGMA_RANGE
    try:
        return check_gain_sigma(text)
    except UsageError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a standard deviation in [{lo:g}, {hi:g}] or 'none' "
                                         "(for example --gain-sigma 0.02 for a sensor calibrated on site, "
                                         "--gain-sigma none for no prior)") from None


#: environment variable with the default ``--workers`` of a single-file fit
WORKERS_ENV = "XH_DAE_WORKERS"


def single_fit_workers(workers: int | None) -> int:
    """The worker processes of a single-file fit: ``--workers``, else ``$XH_DAE_WORKERS``, else
    one per CPU (:func:`~xh_dae.parallel.default_workers`); 0 or 1 runs it in this process.

    The fit is the same on any number (:mod:`xh_dae.estimation.local`); on one CPU there is
    nothing to gain.
    """
    if workers is not None:
        return workers
    raw = os.environ.get(WORKERS_ENV, "").strip()
    if not raw:
        return default_workers()
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        raise UsageError(f"${WORKERS_ENV}={raw!r} is not a number of workers",
                         "set it to 0 or 1 (in this process) or N >= 2, or unset it (one per CPU)")
    return n


def _gain_prior(args) -> float | None:
    """The gains' prior standard deviation (``--gain-sigma``; the library's default if not given;
    None: no prior, or no gains fitted)."""
    from ..estimation.parameters import GAIN_SIGMA

    if not args.gain:
        return None
    s = GAIN_SIGMA if args.gain_sigma is None else args.gain_sigma
    return None if math.isinf(s) else s


def _contact(args) -> tuple:
    """The model parameters fitted as nuisance (``--contact``, ``--crosshead-mass``)."""
    from ..estimation.parameters import CONTACT_NUISANCE, INERTIA_NUISANCE

    return ((CONTACT_NUISANCE if args.contact == "fit" else ())
            + (INERTIA_NUISANCE if args.crosshead_mass == "fit" else ()))


def _options(args):
    from ..estimation import OptimiserOptions
    from ..estimation.initialise import InitOptions

    if not 0 < args.rtol < 1e-2:
        raise UsageError(f"--rtol {args.rtol} is out of range", "use 1e-10 ... 1e-5 (default 1e-8)")
    if args.warmup < 0:
        raise UsageError("--warmup must be >= 0", "default 1")
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers} must be >= 0", "0 or 1 runs serially; N starts N processes")
    if args.gain_sigma is not None and not args.gain:
        raise UsageError("--gain-sigma applies to fitted gains, and --no-gain holds them at 1",
                         "drop one of the two")
    if not args.batch:
        args.workers = single_fit_workers(args.workers)
    opts = OptimiserOptions(jacobian=args.jacobian, workers=None if args.batch else args.workers, loss=args.loss,
                            f_scale=args.f_scale, max_evaluations=args.max_evaluations, ci=args.ci,
                            chi2_max=args.chi2_max, secant=args.secant,
                            **({} if args.model_error is None else {"model_error": args.model_error}),
                            init=InitOptions(enabled=not args.no_init, scan=_scan(args.scan)))
    opts.validate()
    return opts


def _resolve(args):
    """Options, parameter set, fitted names, bounds and channels of a fit (single or batch)."""
    from ..estimation.parameters import parse_bounds, parse_fit_names

    opts = _options(args)
    params = common.resolve_parameters(args)
    names = parse_fit_names(args.fit_names)
    bounds = parse_bounds(args.bounds)
    use = [c.strip() for c in args.channels.split(",") if c.strip()] if args.channels else None
    return opts, params, names, bounds, use


def _configuration(args, params, names, bounds) -> dict:
    return {
        "parameter_set": params.name, "params_option": args.params, "overrides": list(args.overrides),
        "fit": names, "bounds": {k: list(v) for k, v in bounds.items()}, "bias": args.bias,
        "gain": args.gain, "gain_sigma": _gain_prior(args), "contact": args.contact,
        "crosshead_mass": args.crosshead_mass,
        "time_col": args.time_col, "channel_map": list(args.channel),
        "accel_units": args.accel_units, "loss": args.loss, "f_scale": args.f_scale,
        "jacobian": args.jacobian, "workers": args.workers, "max_evaluations": args.max_evaluations,
        "secant": args.secant,
        "init": not args.no_init, "scan": list(_scan(args.scan)), "rod_modes": args.rod_modes,
        "rtol": args.rtol, "warmup": args.warmup, "compiled": not args.interpreted, "ci": args.ci,
        "chi2_max": args.chi2_max, "model_error": args.model_error,
        "revolutions": args.revolutions, "start_revolution": args.start_revolution, "spread": args.spread,
        "block_revolutions": args.block_revolutions, "keyphasor": args.keyphasor,
        "keyphasor_angle_deg": args.keyphasor_angle, "pressure": args.pressure,
        "pressure_crank_end": args.pressure_crank_end, "pressure_units": args.pressure_units,
    }


def _run(args) -> int:
    if args.batch is not None and args.data is not None:
        raise UsageError(f"give either DATA.csv ({args.data}) or --batch PATTERN, not both",
                         "fit one file: xh-fit FILE.csv; a fleet: xh-fit --batch 'DIR/*.csv'")
    if args.batch is None and args.data is None:
        raise UsageError("no data file given", "xh-fit FILE.csv, or xh-fit --batch 'DIR/*.csv' for many files")
    if args.batch is not None and args.spread:
        raise UsageError("--spread applies to a single file", "fit the file on its own: xh-fit FILE.csv --spread N")
    if args.resume and args.restart:  # before the output directory is looked at: one clear message
        raise UsageError("--resume and --restart exclude each other",
                         "--resume keeps a stopped batch's fits, --restart discards them: give one")
    if (args.resume or args.restart) and (args.batch is None or args.out is None):
        flag = "--resume" if args.resume else "--restart"
        raise UsageError(f"{flag} applies to --batch with --out DIR",
                         f"give the stopped batch's command again with {flag}, e.g. "
                         f"xh-fit --batch 'DIR/*.csv' --out FLEET {flag}")
    if args.scheduler is not None and args.batch is None:
        raise UsageError("--scheduler applies to --batch only",
                         "a single fit runs on local worker processes (--workers N, 0 or 1: in this process)")
    return _run_batch(args) if args.batch is not None else _run_single(args)


def _run_single(args) -> int:
    from ..estimation import fit, load_dataset
    from ..estimation.batch import fit_summary
    from ..estimation.dataset import parse_channel_map
    from ..physics.kinematics import crank_speed

    from ..estimation.spread import SpreadOptions

    t_start = time.perf_counter()
    opts, params, names, bounds, use = _resolve(args)
    SpreadOptions(blocks=args.spread or 0, block_revolutions=args.block_revolutions).validate()
    if args.spread and args.keyphasor:
        raise UsageError("--spread with --keyphasor: the block re-fits fold the record at constant speed, "
                         "which the measured speed changes would bias",
                         "leave out --spread, or fit other windows with --start-revolution K")
    measured = _measured(args)
    period = 2 * math.pi / crank_speed(params)
    data = load_dataset(args.data, period=period, time_col=args.time_col,
                        channels=parse_channel_map(args.channel), accel_units=args.accel_units, use=use,
                        **measured)
    for w in data.warnings:
        log.warning("%s", w)
    out = prepare_output_dir(args.out, prefix="fit", force=args.force)
    created_empty = not any(out.iterdir())
    try:
        result = fit(data, params, names, bounds=bounds, bias=args.bias, gain=args.gain,
                     gain_sigma=_gain_prior(args), contact=_contact(args), rod_modes=args.rod_modes,
                     rtol=args.rtol, warmup=args.warmup, compiled=False if args.interpreted else "auto",
                     options=opts, revolutions=args.revolutions, start_revolution=args.start_revolution)
        if not result.fitted:  # the simulation fails even at the best point found
            raise SolverError("the model could not be simulated at any point the fit tried",
                              "check the parameter set (--set) and the bounds (--bounds)")
        from ..estimation.measured import measured_parameters

        # the model's speed and pressure card as the fitted window measured them
        params = measured_parameters(data.window(period, args.revolutions, args.start_revolution), params)
        spread = _spread(args, data, params, result, names, bounds, opts)
    except BaseException:
        if created_empty and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # leave nothing behind for a run that produced nothing
        raise
    summary = fit_summary(result, data, params, _configuration(args, params, names, bounds), str(args.data))
    if spread is not None:
        summary["d_spread"] = spread.to_dict()
    code = summary["exit_code"]
    summary.update({
        "command": " ".join(["xh-fit", *(sys.argv[1:] if args.argv is None else args.argv)]),
        "output_dir": str(out),
        "total_wall_time_s": time.perf_counter() - t_start,
    })
    adequacy = result.model_adequacy or {}
    if adequacy and not adequacy.get("adequate", True):
        log.warning("model-adequacy warning: %s", adequacy.get("summary_line", ""))
        for m in adequacy.get("messages", [])[1:]:
            log.warning("  %s", m)
    if not args.no_plots:
        from ..plotting.fit import plot_fit

        save_figure(plot_fit(result, spread=spread), out / "fit.png")
        summary["figures"] = ["fit.png"]
        if adequacy.get("channels"):
            from ..plotting.adequacy import plot_residuals

            save_figure(plot_residuals(result.angles_rad, result.measured, result.fitted,
                                       result.settings["channel_sigma_prior_m_s2"], adequacy),
                        out / "residuals.png")
            summary["figures"].append("residuals.png")
    write_json(out / "fit.json", summary)
    _report(args, summary, str(result), out)
    return code


def _spread(args, data, params, result, names, bounds, opts):
    """The revolution-to-revolution spread (``--spread``; default: on when the window is not the record)."""
    from ..estimation.spread import DEFAULT_BLOCKS, SpreadOptions, block_spread

    blocks = args.spread
    if data.keyphasor is not None:  # block_spread refuses it (constant-speed folding); off by default
        log.info("d spread: not computed for a keyphasor record (the block re-fits assume constant speed)")
        return None
    if blocks is None:
        blocks = DEFAULT_BLOCKS if result.dataset.get("samples", data.n) < data.n else 0
    so = SpreadOptions(blocks=blocks, block_revolutions=args.block_revolutions)
    so.validate()
    if blocks == 0:
        return None
    spread = block_spread(data, params, result, names, bounds=bounds, options=opts, spread=so,
                          rod_modes=args.rod_modes, compiled=False if args.interpreted else "auto")
    st = spread.to_dict()
    if "std" in st:
        log.info("d spread over %d block(s) of %d revolution(s): mean %.6g m, std %.3g m (%.2g x the blocks' "
                 "standard error), %.1f s", st["blocks_fitted"], so.block_revolutions, st["mean"], st["std"],
                 st["std_over_stderr"], spread.wall_s)
    return spread


def _report(args, payload: dict, text: str, out) -> None:
    """The result on stdout: the JSON object with ``--json``, else the table and where it went."""
    log.info("wrote %s", out)
    if args.json:
        common.emit(args, payload, "")
    else:
        print(text)
        print(f"results in {out}")
        sys.stdout.flush()


def _run_batch(args) -> int:
    from ..estimation.batch import BatchSettings, batch_checkpoint, run_batch
    from ..estimation.dataset import parse_channel_map
    from ..progress import ProgressBar
    from .batch_files import find_files, read_items, write_batch

    t_start = time.perf_counter()
    opts, params, names, bounds, use = _resolve(args)
    _measured(args)  # refuses the single-file options
    # the fit's parameter vector is checked once here (bounds, initial values) so that a usage error
    # is one message and exit 2, not one failed row per file
    from ..estimation import ParameterVector

    ParameterVector(params, names, bounds=bounds)
    out_given = Path(args.out) if args.out is not None else None
    exclude = [out_given / n for n in ("fleet.csv", "fleet.json")] if out_given else []
    files = find_files(args.batch, exclude=exclude)
    if not files:
        raise DataError(f"no file matches --batch {args.batch!r}",
                        "check the pattern (quote it so that the shell does not expand it), e.g. 'data/*.csv'")
    # a batch may write into a non-empty directory (e.g. the data's own) unless a fleet is already there
    if out_given is not None and out_given.is_dir() and not args.force and any(
            (out_given / n).exists() for n in ("fleet.csv", "fleet.json", "fleet.png")):
        raise UsageError(f"output directory {out_given} already holds a fleet (fleet.csv)",
                         "choose a new --out directory, or pass --force to replace its files")
    out = prepare_output_dir(args.out, prefix="fleet", force=True) if out_given else \
        prepare_output_dir(None, prefix="fleet")
    verbose = logging.getLogger("xh_dae").getEffectiveLevel() <= logging.DEBUG
    settings = BatchSettings(
        params=params, names=names, bounds=bounds, bias=args.bias, gain=args.gain, gain_sigma=_gain_prior(args),
        contact=_contact(args),
        rod_modes=args.rod_modes, rtol=args.rtol,
        warmup=args.warmup, compiled=False if args.interpreted else "auto", options=opts,
        time_col=args.time_col, channel_map=parse_channel_map(args.channel), accel_units=args.accel_units,
        use=use, plots=not args.no_plots, log_level=logging.DEBUG if verbose else logging.WARNING,
        revolutions=args.revolutions, start_revolution=args.start_revolution,
        configuration=_configuration(args, params, names, bounds))
    checkpoint = None
    if out_given is not None:  # every finished fit kept until the outputs are written (module doc)
        from ..parallel import CheckpointError

        try:
            checkpoint = batch_checkpoint(out, settings, resume=args.resume, restart=args.restart)
        except CheckpointError as e:
            raise UsageError(str(e), "--resume keeps the stopped batch's fits (same options); --restart discards "
                             "them") from None
    items = read_items(files)
    log.info("%d file(s) match %r; fitting on %s", len(items), args.batch,
             args.scheduler or ("this process" if args.workers is not None and args.workers <= 1 else
                                f"{args.workers or 'one per CPU'} Dask worker process(es)"))
    with ProgressBar("xh-fit batch", len(items)) as bar:
        try:
            batch = run_batch(items, settings, workers=args.workers, scheduler=args.scheduler, progress=bar,
                              pattern=args.batch, checkpoint=checkpoint)
        except ConnectionError as e:
            raise UsageError(str(e), "check --scheduler ADDRESS (tcp://host:port), or leave it out") from None
    extra = {"command": " ".join(["xh-fit", *(sys.argv[1:] if args.argv is None else args.argv)]),
             "configuration": settings.configuration, "output_dir": str(out),
             "total_wall_time_s": time.perf_counter() - t_start, "versions": common.version_string()}
    fleet = write_batch(batch, out, extra)
    _report(args, fleet, _fleet_text(batch), out)
    if checkpoint is not None:
        checkpoint.remove()  # the outputs hold every fit now
    return batch.exit_code


def _fleet_text(batch) -> str:
    """The batch's table on stdout: one line per file."""
    lines = [f"xh-fit --batch {batch.pattern}: {len(batch.rows)} file(s), "
             + ", ".join(f"{v} {k}" for k, v in batch.counts.items())
             + f"; {batch.wall_s:.1f} s on {batch.runner.get('workers')} worker(s) ({batch.runner.get('mode')})"]
    lines.append(f"  {'file':<32} {'status':<15} {'d [mm]':>10} {'95 % interval [mm]':>23} {'chi2':>6}  error")
    for r in batch.rows:
        e = r["estimates"].get("subsidence")
        d = f"{e['value'] * 1e3:10.5f}" if e else f"{'-':>10}"
        ci = f"[{e['ci95'][0] * 1e3:.5f}, {e['ci95'][1] * 1e3:.5f}]" if e else "-"
        chi2 = f"{r['chi2_reduced']:6.3f}" if math.isfinite(r["chi2_reduced"]) else f"{'-':>6}"
        err = r["error"] if len(r["error"]) <= 100 else r["error"][:97] + "..."
        name = Path(r["file"]).name
        lines.append(f"  {name:<32} {r['status']:<15} {d} {ci:>23} {chi2}  {err}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Entry point of ``xh-fit``; returns the exit code."""
    return common.entry(build_parser, _run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
