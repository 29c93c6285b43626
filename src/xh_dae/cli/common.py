"""Plumbing shared by every command-line tool.

Conventions (documented in the README and in each tool's ``--help``):

* data to stdout (a one-line summary, or one JSON object with ``--json``), diagnostics to stderr;
* ``-v``/``-q`` raise/lower the log level; ``--version`` prints the versions of the numerical
  dependencies;
* exit codes: 0 ok, 1 not converged / quality check failed, 2 usage or parameter error,
  3 bad input data, 4 solver failure.

Each tool's ``main(argv=None) -> int`` builds its parser in a testable function and calls
:func:`run` which maps :class:`~xh_dae.errors.XhError` to its exit code.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from .._version import version_string
from ..errors import EXIT_CODES, EXIT_USAGE, DataError, UsageError, XhError
from ..io import atomic_path, to_json

log = logging.getLogger("xh_dae")

EXIT_CODE_EPILOG = "exit codes:\n" + "\n".join(f"  {k}  {v}" for k, v in EXIT_CODES.items())


class _VersionAction(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="print the versions of xh-dae and its numerical dependencies and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_string())
        parser.exit(0)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors exit with code 2 and a one-line hint."""

    def error(self, message):  # pragma: no cover - exercised through CLI tests
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the options every tool shares: ``--json``, ``-v``, ``-q``, ``--version``."""
    p = _Parser(prog=prog, description=description, epilog=EXIT_CODE_EPILOG,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_options(p)
    return p


def add_common_options(p: argparse.ArgumentParser) -> None:
    """Add ``--json``, ``-v/--verbose``, ``-q/--quiet`` and ``--version`` to ``p``."""
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (everything else goes to stderr)")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (repeatable)")
    p.add_argument("-q", "--quiet", action="count", default=0, help="less log output (repeatable)")
    p.add_argument("--version", action=_VersionAction)


def configure_logging(verbose: int = 0, quiet: int = 0) -> None:
    """Send library log records to stderr; the level follows ``-v``/``-q``."""
    level = logging.INFO + 10 * (quiet - verbose)
    level = min(max(level, logging.DEBUG), logging.CRITICAL)
    root = logging.getLogger("xh_dae")
    root.handlers[:] = []
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(levelname)s: %(message)s" if level > logging.DEBUG
                                     else "%(levelname)s %(name)s: %(message)s"))
    root.addHandler(h)
    root.setLevel(level)
    root.propagate = False


def run(body: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
        argv: Sequence[str] | None) -> int:
    """Parse ``argv``, configure logging and call ``body(args)``; map errors to exit codes.

    Returns
    -------
    int
        ``body``'s return value, or the :attr:`~xh_dae.errors.XhError.exit_code` of a raised
        error (its message printed on stderr as ``prog: error: ...``).
    """
    args = parser.parse_args(argv)
    configure_logging(getattr(args, "verbose", 0), getattr(args, "quiet", 0))
    try:
        return int(body(args) or 0)
    except XhError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130


def entry(build_parser: Callable[[], argparse.ArgumentParser],
          body: Callable[[argparse.Namespace], int], argv: Sequence[str] | None) -> int:
    """What every tool's ``main(argv)`` does: build the parser, record ``argv`` (for the command
    line written into the results) and :func:`run` ``body``."""
    parser = build_parser()
    parser.set_defaults(argv=None if argv is None else list(argv))
    return run(body, parser, argv)


def add_parameter_options(p: argparse.ArgumentParser) -> None:
    """``--params FILE.toml|NAME`` and repeatable ``--set KEY=VALUE``."""
    from ..parameters import builtin_sets

    p.add_argument("--params", default="default", metavar="FILE.toml|NAME",
                   help="parameter set: a TOML file or a built-in name "
                        f"({', '.join(builtin_sets())}); default: default")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter (SI units, same keys as the TOML file); repeatable")


def add_output_options(p: argparse.ArgumentParser) -> None:
    """``--out DIR`` and ``--force``."""
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default: a fresh directory under ./xh_out/)")
    p.add_argument("--force", action="store_true",
                   help="write into an existing non-empty --out directory (files replaced atomically)")


def add_record_column_options(p: argparse.ArgumentParser) -> argparse._ArgumentGroup:
    """The "data columns" group of a command that reads a record (``xh-fit``, ``xh-report monitor``):
    ``--time-col``, ``--channel`` and ``--accel-units``, as :func:`~xh_dae.estimation.load_dataset`
    takes them. Returns the group, for a command's own column options."""
    g = p.add_argument_group("data columns")
    g.add_argument("--time-col", default="time [s]", metavar="NAME",
                   help="name of the time column [s] (default 'time [s]')")
    g.add_argument("--channel", action="append", default=[], metavar="MODEL=CSV",
                   help="map a CSV column to a model channel, e.g. 'a_y3 [m/s^2]=accY' (also "
                        "'crank angle [deg]=keyphasor'); repeatable")
    g.add_argument("--accel-units", choices=("m/s^2", "g"), default=None,
                   help="units of every acceleration column (1 g = 9.80665 m/s^2); default: the unit "
                        "in the column's name ('a_y3 [g]', 'a_y3 [m/s^2]'), m/s^2 if it has none")
    return g


def check_dpi(dpi: float, default: float) -> None:
    """UsageError unless a ``--dpi`` is in 30..400 (the message names the command's default)."""
    if not 30 <= dpi <= 400:
        raise UsageError(f"--dpi {dpi:g} is out of range", f"use 30..400 (default {default:g})")


def resolve_parameters(args: argparse.Namespace):
    """The :class:`~xh_dae.parameters.ParameterSet` named by ``--params`` with ``--set`` applied."""
    from ..parameters import load_parameter_set, parse_assignment

    overrides = dict(parse_assignment(s) for s in args.overrides)
    return load_parameter_set(args.params, overrides)


def emit(args: argparse.Namespace, summary: dict, line: str) -> None:
    """Print the result: one JSON object with ``--json``, else the one-line summary."""
    if getattr(args, "json", False):
        print(to_json(summary, indent=None))
    else:
        print(line)
    sys.stdout.flush()


def add_pressure_options(p: argparse.ArgumentParser) -> None:
    """``--pressure-card FILE.csv`` and ``--pressure-units Pa|bar|psi`` (measured cylinder pressure)."""
    from ..physics.pressure_card import UNITS

    g = p.add_argument_group("measured cylinder pressure")
    g.add_argument("--pressure-card", default=None, metavar="FILE.csv",
                   help="pressure over one revolution instead of the polytropic cycle: columns "
                        "'crank angle [deg]', 'p_head [Pa]' and, double-acting, 'p_crank [Pa]' "
                        "(absolute; periodic linear interpolation in the crank angle)")
    g.add_argument("--pressure-units", default=None, choices=tuple(UNITS),
                   help="unit of the card's pressures (absolute); default: the unit in its column "
                        "headers ('p_head [bar]'), Pa if they name none")


def apply_pressure_card(args: argparse.Namespace, params):
    """``params`` with the card of ``--pressure-card`` (if given) as its ``pressure_card``.

    Raises
    ------
    DataError
        A bad card (exit code 3), including a card without ``p_crank`` for a double-acting set.
    """
    if getattr(args, "pressure_card", None) is None:
        if getattr(args, "pressure_units", None) is not None:
            raise UsageError("--pressure-units needs --pressure-card", "give the card: --pressure-card FILE.csv")
        return params
    from ..physics.pressure_card import PressureCard

    card = PressureCard.from_csv(args.pressure_card, args.pressure_units)
    if card.double_acting != bool(params["double_acting"]):
        if params["double_acting"]:
            raise DataError(f"pressure card {args.pressure_card} has no 'p_crank [{card.units}]' column, "
                            f"which the double-acting parameter set {params.name!r} needs",
                            "add the crank-end pressure as a column 'p_crank [Pa]', or --set double_acting=false")
        raise DataError(f"pressure card {args.pressure_card} has a p_crank column but the parameter set "
                        f"{params.name!r} is single-acting",
                        "remove the p_crank column, or --set double_acting=true")
    log.info("gas force from %s", card)
    return params.updated(pressure_card=card)


def copy_pressure_card(params, out_dir) -> str | None:
    """Copy the parameter set's card file into ``out_dir`` as ``pressure_card.csv``; its name or None.

    So that the results folder reproduces the run by itself (``--params out_dir/params.toml``).
    """
    card = params.get("pressure_card")
    if card is None or not card.source or not Path(card.source).is_file():
        return None
    data = Path(card.source).read_bytes()
    with atomic_path(Path(out_dir) / "pressure_card.csv") as tmp:
        tmp.write_bytes(data)
    return "pressure_card.csv"
