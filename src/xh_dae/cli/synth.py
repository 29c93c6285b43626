"""``xh-synth``: synthetic crosshead accelerometer data from the DAE, with its truth.

Simulates the contact-guide DAE for one parameter set (``--params``/``--set``), samples the
accelerations at ``--rate`` over ``--cycles`` revolutions, adds white noise at ``--noise`` times
each channel's RMS (seeded by ``--seed``), optionally a phase offset and a sensor bias, and writes

* ``--out accel.csv`` — ``time [s]``, ``crank angle [deg]`` (unless ``--no-crank-angle``), and the
  channels (``a_y3 [m/s^2]``, ``a3 [m/s^2]``), readable by ``xh-fit`` as it is;
* ``accel.truth.json`` beside it — the true values, noise levels, seed and settings.

``--timestamp ISO`` (the time of the first sample, ISO 8601; UTC without an offset) adds the column
``timestamp [UTC]`` (every sample's absolute time) and puts the stamp into the file names:
``{timestamp}`` in ``--out`` is replaced by it, else it is appended to the stem
(``accel.csv`` -> ``accel_20260115T000000Z.csv``), so that a series of records for
``xh-report trend`` is one command per record.

``--pressure-card FILE`` drives the model with a measured pressure card instead of the polytropic
cycle (recorded in the truth); ``--write-pressure`` adds the model's cylinder pressures per sample,
``p_head [Pa]`` and, double-acting, ``p_crank [Pa]`` (noise-free).

``--speed-variation FRACTION`` drives the DAE at a slowly varying speed (±FRACTION about
``speed_rpm``, period ``--speed-period`` revolutions; :mod:`xh_dae.physics.drive`);
``--keyphasor`` writes a once-per-revolution pulse column ``keyphasor [V]`` whose rising edge
marks ``--keyphasor-angle`` (default 0 deg, head-end dead centre), for ``xh-fit --keyphasor``.

See :mod:`xh_dae.estimation.synth` for the method.
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

from .._version import __version__
from ..errors import UsageError
from ..io import write_csv, write_json
from . import common

log = logging.getLogger(__name__)


def build_parser():
    p = common.base_parser(
        "xh-synth",
        "Write synthetic crosshead accelerometer data (CSV) simulated with the contact-guide DAE,\n"
        "plus its truth (JSON). Example:\n"
        "  xh-synth --set subsidence=2e-4 --noise 0.05 --seed 1 --rate 10000 --cycles 2 --out accel.csv")
    common.add_parameter_options(p)
    common.add_pressure_options(p)
    p.add_argument("--write-pressure", action="store_true",
                   help="also write the model's cylinder pressures per sample: 'p_head [Pa]' and, "
                        "double-acting, 'p_crank [Pa]' (noise-free)")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="CSV file to write (truth: FILE.truth.json)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.add_argument("--noise", type=float, default=0.05, metavar="FRACTION",
                   help="white-noise standard deviation as a fraction of each channel's RMS (default 0.05)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise generator (default 0)")
    p.add_argument("--rate", type=float, default=10_000.0, metavar="HZ", help="sampling rate (default 10000)")
    p.add_argument("--cycles", type=float, default=2.0, metavar="N",
                   help="revolutions covered by the samples (default 2)")
    p.add_argument("--phase", type=float, default=0.0, metavar="DEG",
                   help="crank angle at the first sample [deg] (default 0)")
    p.add_argument("--bias", action="append", default=[], metavar="[CHANNEL=]VALUE",
                   help="sensor offset [m/s^2], for every channel or one (a_y3=0.5); repeatable")
    p.add_argument("--channels", default="a_y3,a3", metavar="NAME,NAME",
                   help="channels to write (default a_y3,a3)")
    p.add_argument("--no-crank-angle", action="store_true",
                   help="leave out the crank-angle (key-phasor) column: xh-fit then estimates the phase")
    p.add_argument("--rod-modes", type=int, default=4, metavar="N", help="rod functions (default 4)")
    p.add_argument("--rtol", type=float, default=1e-10, help="IDAS relative tolerance (default 1e-10)")
    p.add_argument("--warmup", type=int, default=3, metavar="N",
                   help="warm-up revolutions before the first sample (default 3)")
    p.add_argument("--timestamp", default=None, metavar="ISO",
                   help="time of the first sample (ISO 8601, e.g. 2026-01-15T08:00:00Z; UTC without an offset): "
                        "written as a 'timestamp [UTC]' column and into the file name ('{timestamp}' in --out, "
                        "else appended to its stem)")
    _add_speed_options(p)
    return p


def timestamped_path(out: Path, seconds: float) -> Path:
    """``--out`` with the record's stamp (``20260115T000000Z``): ``{timestamp}`` replaced, else
    ``_STAMP`` appended to the stem (module doc)."""
    from ..timestamps import file_stamp

    stamp = file_stamp(seconds)
    if "{timestamp}" in out.name:
        return out.with_name(out.name.replace("{timestamp}", stamp))
    return out.with_name(f"{out.stem}_{stamp}{out.suffix or '.csv'}")


def _add_speed_options(p) -> None:
    """Varying speed and keyphasor (``--speed-variation``, ``--keyphasor``)."""
    from ..physics.drive import DEFAULT_PERIOD_REVOLUTIONS

    g = p.add_argument_group("varying speed and keyphasor")
    g.add_argument("--speed-variation", type=float, default=0.0, metavar="FRACTION",
                   help="drive the DAE at a speed swinging by +-FRACTION about speed_rpm (e.g. 0.02; "
                        "default 0: constant speed)")
    g.add_argument("--speed-period", type=float, default=DEFAULT_PERIOD_REVOLUTIONS, metavar="REVS",
                   help=f"period of the speed swing in revolutions (default {DEFAULT_PERIOD_REVOLUTIONS:g})")
    g.add_argument("--keyphasor", action="store_true",
                   help="write a once-per-revolution pulse column 'keyphasor [V]' (0/5 V) for xh-fit --keyphasor")
    g.add_argument("--keyphasor-angle", type=float, default=0.0, metavar="DEG",
                   help="crank angle of the keyphasor's rising edge [deg] (default 0: head-end dead centre)")


def _bias(items) -> dict | float | None:
    if not items:
        return None
    out: dict = {}
    for item in items:
        if "=" in item:
            name, _, val = item.partition("=")
            from ..estimation.dataset import channel_label

            key = channel_label(name)
        else:
            key, val = "*", item
        try:
            out[key] = float(val)
        except ValueError:
            raise UsageError(f"--bias {item!r}: {val!r} is not a number", "e.g. --bias 0.5 or --bias a_y3=0.5") from None
    if list(out) == ["*"]:
        return out["*"]
    if "*" in out:
        raise UsageError("--bias: give one value for all channels or per channel, not both", "e.g. --bias a_y3=0.5")
    return out


def truth_path(csv_path: Path) -> Path:
    """``accel.csv`` -> ``accel.truth.json`` (beside it)."""
    csv_path = Path(csv_path)
    stem = csv_path.name[:-4] if csv_path.name.lower().endswith(".csv") else csv_path.name
    return csv_path.with_name(stem + ".truth.json")


def _run(args) -> int:
    from ..estimation.synth import synthesize

    out = Path(args.out)
    start_time = None
    if "{timestamp}" in out.name and args.timestamp is None:
        raise UsageError(f"--out {out} has a {{timestamp}} placeholder but no --timestamp is given",
                         "add --timestamp ISO (e.g. 2026-01-15T08:00:00Z), or name the file without it")
    if args.timestamp is not None:
        from ..timestamps import parse_timestamp

        try:
            start_time = parse_timestamp(args.timestamp)
        except ValueError as e:
            raise UsageError(f"--timestamp: {e}", "write the time of the first sample as ISO 8601, "
                                                   "e.g. --timestamp 2026-01-15T08:00:00Z") from None
        out = timestamped_path(out, start_time)
    tpath = truth_path(out)
    if out.is_dir():
        raise UsageError(f"--out {out} is a directory", "give a file name, e.g. --out accel.csv")
    for path in (out, tpath):
        if path.exists() and not args.force:
            raise UsageError(f"{path} already exists", "choose another --out or pass --force to replace it")
    if not 0 < args.rtol < 1e-2:
        raise UsageError(f"--rtol {args.rtol} is out of range", "use 1e-12 ... 1e-4 (default 1e-10)")
    params = common.apply_pressure_card(args, common.resolve_parameters(args))
    channels = [c.strip() for c in args.channels.split(",") if c.strip()]
    if not channels:
        raise UsageError("--channels names no channel", "e.g. --channels a_y3,a3")
    table, truth = synthesize(params, noise=args.noise, seed=args.seed, rate=args.rate, cycles=args.cycles,
                              phase=math.radians(args.phase), bias=_bias(args.bias), channels=channels,
                              rod_modes=args.rod_modes, rtol=args.rtol, warmup=args.warmup,
                              crank_angle=not args.no_crank_angle, write_pressure=args.write_pressure,
                              start_time=start_time,
                              speed_variation=args.speed_variation, speed_period=args.speed_period,
                              keyphasor=args.keyphasor, keyphasor_angle=math.radians(args.keyphasor_angle))
    truth.update({"csv": out.name, "xh_dae_version": __version__, "versions": common.version_string(),
                  "command": " ".join(["xh-synth", *(sys.argv[1:] if args.argv is None else args.argv)])})
    write_csv(out, table)
    write_json(tpath, truth)
    d = truth["parameters"]
    line = (f"wrote {out} ({truth['samples']} samples at {args.rate:g} Hz, {args.cycles:g} revolutions, "
            f"noise {100 * args.noise:g} % of RMS; d = {d['subsidence']:.6g} m, m3 = "
            f"{d['reciprocating_mass']:.6g} kg, E I = {d['rod_bending_stiffness']:.6g} N m^2) and {tpath}")
    common.emit(args, {**truth, "csv_path": str(out), "truth_path": str(tpath)}, line)
    return 0


def main(argv=None) -> int:
    """Entry point of ``xh-synth``; returns the exit code."""
    return common.entry(build_parser, _run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
