"""``xh-sim``: simulate the crank–conrod–crosshead train for one parameter set.

Writes into the output directory (a fresh ``./xh_out/sim-<time>/`` by default):

* ``timeseries.csv`` — one row per output crank angle, unit-bearing headers;
* ``summary.json``   — resolved parameters, jump angles [deg], their sensitivity to
  subsidence [deg/mm], rod-load reversal, versions and the command line;
* ``params.toml``    — the resolved parameter set (``--params`` it to reproduce the run);
* ``pressure_card.csv`` — with ``--pressure-card``: a copy of the card (``params.toml`` names it
  with its SHA-256);
* PNG figures.
"""

from __future__ import annotations

import logging
import sys
import time

from .._version import __version__
from ..errors import UsageError
from ..io import prepare_output_dir, save_figure, write_csv, write_json, write_text
from . import common

log = logging.getLogger(__name__)

MODELS = ("dae", "quasi-static")


def build_parser():
    p = common.base_parser(
        "xh-sim",
        "Simulate a reciprocating-compressor crosshead with subsidence and find its jump angles.\n"
        "With no arguments: the embedded default parameter set, results in a fresh ./xh_out/ folder.")
    p.add_argument("--model", choices=MODELS, default="dae",
                   help="dae: index-reduced CasADi/IDAS DAE with a Rayleigh-Ritz rod and guide "
                        "contact (default); quasi-static: the paper's model")
    common.add_parameter_options(p)
    common.add_pressure_options(p)
    common.add_output_options(p)
    p.add_argument("--points-per-rev", type=int, default=3600, metavar="N",
                   help="output crank angles per revolution (default 3600, i.e. every 0.1 deg)")
    g = p.add_argument_group("dynamic model (--model dae)")
    g.add_argument("--guide", choices=("contact", "bilateral"), default="contact",
                   help="contact: lower and upper guide with clearance, compliant contacts "
                        "(default); bilateral: y3 = -d held, the paper's model")
    g.add_argument("--rod-modes", type=int, default=4, metavar="N",
                   help="Rayleigh-Ritz functions of the piston rod (default 4; 0 = static rod law)")
    g.add_argument("--cycles", type=int, default=3, metavar="N",
                   help="revolutions to simulate; results are those of the last (default 3)")
    g.add_argument("--rtol", type=float, default=1e-8, help="IDAS relative tolerance (default 1e-8)")
    g.add_argument("--atol", default="scaled", metavar="scaled|VALUE",
                   help="IDAS absolute tolerance: 'scaled' (default) gives each state rtol x its "
                        "characteristic scale (clearance, stroke, frequencies); a number applies to all")
    g.add_argument("--max-steps", type=int, default=100_000, metavar="N",
                   help="IDAS step limit between two output points (default 100000; a run that "
                        "needs more stops with exit code 4)")
    g.add_argument("--interpreted", action="store_true",
                   help="do not compile the model to C (slower; compiled code is cached on disk)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    return p


def _run(args) -> int:
    from ..models.quasi_static import QuasiStaticModel
    from ..parameters import to_toml

    if args.points_per_rev < 8:
        raise UsageError(f"--points-per-rev {args.points_per_rev} is too small", "use at least 8 (default 3600)")
    params = common.apply_pressure_card(args, common.resolve_parameters(args))
    qs = QuasiStaticModel(params)
    dyn = None
    if args.model == "dae":
        from ..models.dynamic import DynamicModel

        try:
            atol = args.atol if args.atol == "scaled" else float(args.atol)
        except ValueError:
            raise UsageError(f"--atol {args.atol!r} is neither 'scaled' nor a number",
                             "use --atol scaled (default) or e.g. --atol 1e-10") from None
        if not isinstance(atol, str) and not atol > 0:
            raise UsageError(f"--atol {atol:g} must be positive", "use e.g. --atol 1e-10")
        dyn = DynamicModel(params, args.guide, args.rod_modes, rtol=args.rtol, atol=atol,
                           compiled=False if args.interpreted else "auto")
        if args.cycles < 1:
            raise UsageError(f"--cycles {args.cycles} must be at least 1", "use --cycles 3 (default)")
        if args.max_steps < 100:
            raise UsageError(f"--max-steps {args.max_steps} is too small", "use at least 100 (default 100000)")
    out = prepare_output_dir(args.out, prefix="sim", force=args.force)
    created_empty = not any(out.iterdir())
    t0 = time.perf_counter()
    try:
        qs_summary = qs.summary()
        if dyn is None:
            df = qs.timeseries(args.points_per_rev)
            summary = qs_summary
        else:
            from ..progress import ProgressBar

            with ProgressBar("xh-sim: revolutions", args.cycles,
                             enabled=None if args.cycles >= 5 else False) as bar:
                res = dyn.simulate(args.cycles, args.points_per_rev, progress=bar,
                                   max_num_steps=args.max_steps)
            df = res.timeseries()
            summary = res.summary()
            summary["quasi_static"] = {k: qs_summary[k] for k in
                                       ("jump_angles_deg", "jump_sensitivity_deg_per_mm", "rod_load_reversal")}
    except BaseException:
        if created_empty and not any(out.iterdir()):
            out.rmdir()  # leave nothing behind for a run that produced nothing
        raise
    elapsed = time.perf_counter() - t0
    summary = {
        **summary,
        "parameter_set": params.name,
        "parameters": params.to_dict(),
        "points_per_rev": args.points_per_rev,
        "pressure_card": None if params.get("pressure_card") is None else params["pressure_card"].to_dict(),
        "wall_time_s": elapsed,
        "xh_dae_version": __version__,
        "versions": common.version_string(),
        "command": " ".join(["xh-sim", *(sys.argv[1:] if args.argv is None else args.argv)]),
        "output_dir": str(out),
    }
    write_csv(out / "timeseries.csv", df)
    card_copy = common.copy_pressure_card(params, out)
    if card_copy:
        summary["pressure_card"]["copy"] = card_copy
    write_text(out / "params.toml", to_toml(params, card_path=card_copy))
    if not args.no_plots:
        figs = _figures(args, params, df, summary, qs_summary)
        for name, fig in figs.items():
            save_figure(fig, out / name)
        summary["figures"] = sorted(figs)
    write_json(out / "summary.json", summary)
    d_mm = params["subsidence"] * 1e3
    if "liftoff_angles_deg" in summary:
        lift = ", ".join(f"{a:.2f}" for a in summary["liftoff_angles_deg"])
        line = (f"dae ({args.guide}, N = {args.rod_modes}): {summary['jumps_per_revolution']} jumps per "
                f"revolution, lift-off at {lift} deg, {summary['impacts_per_revolution']} impacts, "
                f"peak |a_y3| {summary['peak_vertical_acceleration_m_s2']:.3g} m/s^2 (d = {d_mm:g} mm); "
                f"results in {out}")
    else:
        angles = ", ".join(f"{a:.2f}" for a in summary["jump_angles_deg"])
        name = "quasi-static" if args.model == "quasi-static" else f"dae (bilateral, N = {args.rod_modes})"
        line = (f"{name}: {summary['jumps_per_revolution']} jumps per revolution at {angles} deg "
                f"(d = {d_mm:g} mm); results in {out}")
    if params.get("pressure_card") is not None:
        line = line.replace("; results in", f"; gas force from {params['pressure_card']}; results in")
    log.info("wrote %s", out)
    common.emit(args, summary, line)
    return 0


def _figures(args, params, df, summary, qs_summary) -> dict:
    from ..plotting import quasi_static as qp

    title = f"Guide normal force, d = {params['subsidence'] * 1e3:g} mm"
    if args.model == "quasi-static":
        return {
            "guide_force.png": qp.plot_guide_force(df, summary["jump_angles_deg"], title=title),
            "kinematics.png": qp.plot_kinematics(df),
            "pressure.png": qp.plot_pressure(df),
            "forces.png": qp.plot_forces(df),
        }
    from ..physics.kinematics import crank_speed
    from ..plotting import dynamic as dp

    figs = {
        "guide_force.png": qp.plot_guide_force(df, summary.get("jump_angles_deg", qs_summary["jump_angles_deg"]),
                                               title=title + " (DAE; dashed: jump angles)"),
        "acceleration.png": dp.plot_acceleration(df, crank_speed(params)),
        "pressure.png": qp.plot_pressure(df),
        "forces.png": qp.plot_forces(df),
    }
    if args.guide == "contact":
        figs["vertical_motion.png"] = dp.plot_vertical_motion(df, params, summary, qs_summary["jump_angles_deg"])
        figs["contact_forces.png"] = dp.plot_contact_forces(df)
    return figs


def main(argv=None) -> int:
    """Entry point of ``xh-sim``; returns the exit code."""
    return common.entry(build_parser, _run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
