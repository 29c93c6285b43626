"""The options of ``xh-report sensitivity``: parsing and checking them before any work starts.

The library (:mod:`xh_dae.analysis.sensitivity`) checks its arguments under their Python names;
here they get the command line's (:data:`CLI_NAMES`: ``--param``, ``--range``, ``--param2``, ...),
so that every message names the option to change. Everything is checked before the parameter set
is resolved and before the output directory is touched, so a bad option exits 2 and writes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..analysis.sensitivity import ArgumentNames, SweepRange
from ..analysis.sensitivity.ranges import DEFAULT_N, DEFAULT_N2, check_param
from ..analysis.sensitivity.registry import check_model
from ..errors import UsageError
from . import common

#: the names of the sweep's arguments on the command line (for the library's error messages)
CLI_NAMES = ArgumentNames(param="--param", values="--range", param2="--param2", values2="--range2",
                          branch="--branch", model="--model", values_form=" LO:HI:N", cli=True)
#: the DAE model's options (``--guide``, ...) as keywords of its point function
DAE_OPTIONS = ("guide", "rod_modes", "cycles", "points_per_rev")


def parse_range(text: str, option: str = "--range", default_n: int = DEFAULT_N) -> SweepRange:
    """Parse ``LO:HI:N`` (or ``LO:HI``, N = ``default_n``) into a :class:`~xh_dae.analysis.sensitivity.SweepRange`.

    Raises
    ------
    UsageError
        Not three (or two) fields, not numbers, LO ≥ HI, N < 2 or N > 100 000.
    """
    parts = [t.strip() for t in str(text).split(":")]
    example = f"for example {option} 0:5e-4:101 (LO:HI:N, SI units)"
    if len(parts) not in (2, 3):
        raise UsageError(f"{option} {text!r}: expected LO:HI:N", example)
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"{option} {text!r}: LO and HI must be numbers", example) from None
    try:
        n = int(parts[2]) if len(parts) == 3 else int(default_n)
    except ValueError:
        raise UsageError(f"{option} {text!r}: N must be an integer", example) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise UsageError(f"{option} {text!r}: need finite LO < HI", example)
    if not 2 <= n <= 100_000:
        raise UsageError(f"{option} {text!r}: N = {n} must be between 2 and 100000", example)
    return SweepRange(lo, hi, n)


@dataclass(frozen=True)
class SensitivityOptions:
    """The checked options of one ``xh-report sensitivity`` run.

    Attributes
    ----------
    sweep, sweep2
        ``--range`` and ``--range2`` (``None``: the library's default range).
    model_options
        The DAE's options given (``None`` for the quasi-static model).
    range_text
        How the range was given, for the report (``""``: default).
    """

    sweep: SweepRange | None
    sweep2: SweepRange | None
    model_options: dict | None
    range_text: str


def check_sensitivity_options(args) -> SensitivityOptions:
    """Check the sensitivity subcommand's options (module doc).

    Raises
    ------
    UsageError
        An option out of range, options that need another one, DAE options without ``--model dae``.
    ParameterError
        An unknown parameter name.
    """
    common.check_dpi(args.dpi, 110)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers} must be >= 0", "0 or 1 runs serially; N starts N processes")
    if args.range2 is not None and args.param2 is None:
        raise UsageError("--range2 needs --param2", "for example --param2 speed_rpm --range2 300:700:41")
    if args.branch is not None and args.param2 is None:
        raise UsageError("--branch selects the branch of the 2-D map and needs --param2",
                         "add --param2 NAME (and --range2 LO:HI:N)")
    dae_opts = {k: getattr(args, k) for k in DAE_OPTIONS if getattr(args, k) is not None}
    if dae_opts and args.model != "dae":
        given = ", ".join(CLI_NAMES.option(k) for k in dae_opts)
        raise UsageError(f"{given}: options of the DAE model", "add --model dae")
    check_model(args.model, dae_opts, CLI_NAMES)
    check_param(args.param, CLI_NAMES.param, CLI_NAMES)
    if args.param2 is not None:
        check_param(args.param2, CLI_NAMES.param2, CLI_NAMES)
    sweep = parse_range(args.sweep_range) if args.sweep_range is not None else None
    sweep2 = parse_range(args.range2, "--range2", DEFAULT_N2) if args.range2 is not None else None
    return SensitivityOptions(sweep, sweep2, dae_opts if args.model == "dae" else None,
                              "" if sweep is None else f"--range {args.sweep_range}")
