"""Typed errors with the command-line exit code each maps to.

Every error the library raises on purpose derives from :class:`XhError`. The CLI catches
``XhError``, prints its message (which names the problem and the fix) on stderr and exits
with :attr:`XhError.exit_code`. The codes are documented in the README and in ``--help``.

====  ==============================================================
code  meaning
====  ==============================================================
0     success
1     finished, but not converged / a quality check failed / a danger level exceeded (trend)
2     usage or parameter error (bad option, invalid parameter set)
3     bad input data (malformed CSV, NaN, non-increasing time, ...)
4     solver failure (IDAS error, no consistent initial values, ...)
====  ==============================================================
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_NOT_CONVERGED = 1
EXIT_USAGE = 2
EXIT_DATA = 3
EXIT_SOLVER = 4

EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_NOT_CONVERGED: "finished but not converged, a quality check failed, or a danger level is exceeded "
                        "(xh-report trend)",
    EXIT_USAGE: "usage or parameter error",
    EXIT_DATA: "bad input data",
    EXIT_SOLVER: "solver failure",
}


class XhError(Exception):
    """Base class of the errors xh-dae raises on purpose.

    Parameters
    ----------
    message
        What went wrong, in words a user understands.
    hint
        What to do about it; ``str(error)`` is ``"message (hint: hint)"``, or the message alone
        without a hint.
    """

    exit_code = EXIT_USAGE

    def __init__(self, message: str, hint: str | None = None):
        self.message = message
        self.hint = hint
        super().__init__(message if not hint else f"{message} (hint: {hint})")


class ParameterError(XhError, ValueError):
    """An invalid parameter value, an unknown key or a locked mechanism (exit code 2)."""

    exit_code = EXIT_USAGE


class UsageError(XhError, ValueError):
    """A bad command-line option or combination of options (exit code 2)."""

    exit_code = EXIT_USAGE


class DataError(XhError, ValueError):
    """Malformed or unusable input data (exit code 3)."""

    exit_code = EXIT_DATA


class SolverError(XhError, RuntimeError):
    """A numerical solver failed (exit code 4).

    Parameters
    ----------
    message, hint
        As for :class:`XhError`.
    time, crank_angle_deg
        Where the failure happened, when known.
    flag
        The solver's own failure flag (e.g. ``"IDA_CONV_FAIL"``), when known.
    """

    exit_code = EXIT_SOLVER

    def __init__(self, message: str, hint: str | None = None, *, time: float | None = None,
                 crank_angle_deg: float | None = None, flag: str | None = None):
        self.time = time
        self.crank_angle_deg = crank_angle_deg
        self.flag = flag
        where = []
        if time is not None:
            where.append(f"t = {time:.6g} s")
        if crank_angle_deg is not None:
            where.append(f"crank angle {crank_angle_deg:.3f} deg")
        if where:
            message = f"{message} at {', '.join(where)}"
        super().__init__(message, hint)


class NotConvergedError(XhError, RuntimeError):
    """An iteration finished without meeting its tolerance (exit code 1)."""

    exit_code = EXIT_NOT_CONVERGED
