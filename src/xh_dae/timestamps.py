"""Record timestamps: ISO 8601 text at the edges, POSIX seconds (UTC) inside.

A record's time is the instant of its first sample. ``xh-synth --timestamp`` writes it into the
record in two places, which ``xh-report trend`` reads back:

* the column :data:`COLUMN` (``timestamp [UTC]``), the absolute time of every sample
  (``2026-01-15T00:00:00.000100Z``); a record's time is its first data row. The fit's loader
  reads only the columns it needs, so the column changes nothing for ``xh-fit``;
* the file name, as the basic ISO 8601 form ``20260115T000000Z`` (no colons, so every file
  system takes it; :func:`file_stamp`), which ``--timestamp-from name`` finds with
  :data:`NAME_PATTERN`.

Timestamps without a UTC offset are taken as UTC (a monitoring system's local time must carry
its offset, e.g. ``+01:00``).
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import re
from pathlib import Path

import numpy as np

#: the timestamp column of a record (ISO 8601, UTC)
COLUMN = "timestamp [UTC]"
#: column names read as a record's timestamp when no other is given, in this order
COLUMNS = (COLUMN, "timestamp")
#: the default pattern of a timestamp in a file name: basic ISO 8601 (``20260115T000000Z``, as
#: ``xh-synth`` writes it) or an extended date with an optional time (``2026-01-15``,
#: ``2026-01-15T10-30-00``: colons are rare in file names, so ``-`` is accepted between the
#: time fields)
NAME_PATTERN = (r"(?P<ts>\d{8}T\d{4}(?:\d{2})?Z?|\d{8}|\d{4}-\d{2}-\d{2}"
                r"(?:[T_ ]\d{2}[-:]\d{2}(?:[-:]\d{2})?Z?)?)")

_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
_DASHED_TIME = re.compile(r"^(\d{4}-\d{2}-\d{2})[T_ ](\d{2})-(\d{2})(?:-(\d{2}))?(Z?)$")


def parse_timestamp(text: str) -> float:
    """POSIX seconds (UTC) of an ISO 8601 timestamp (module doc: no offset means UTC).

    Accepts what :meth:`datetime.datetime.fromisoformat` accepts (extended and basic forms,
    ``Z``, offsets, a date alone) and the file-name form with ``-`` between the time fields
    (``2026-01-15T10-30-00``).

    Raises
    ------
    ValueError
        With the text quoted, when it is not an ISO 8601 timestamp.
    """
    s = str(text).strip()
    m = _DASHED_TIME.match(s)
    if m:
        s = f"{m.group(1)}T{m.group(2)}:{m.group(3)}:{m.group(4) or '00'}{m.group(5)}"
    try:
        t = _dt.datetime.fromisoformat(s)
    except ValueError:
        raise ValueError(f"{text!r} is not an ISO 8601 timestamp (e.g. 2026-01-15T08:30:00Z)") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    return (t - _EPOCH).total_seconds()


def to_datetime(seconds: float) -> _dt.datetime:
    """The UTC :class:`~datetime.datetime` of POSIX seconds."""
    return _EPOCH + _dt.timedelta(seconds=float(seconds))


def format_timestamp(seconds: float, digits: int = 0) -> str:
    """Extended ISO 8601 in UTC, ``2026-01-15T08:30:00Z`` (``digits`` decimals of the second, <= 6)."""
    if not math.isfinite(seconds):
        return ""
    t = to_datetime(round(float(seconds), digits))
    text = t.strftime("%Y-%m-%dT%H:%M:%S")
    if digits > 0:
        text += f".{t.microsecond:06d}"[:digits + 1]
    return text + "Z"


def format_date(seconds: float) -> str:
    """The UTC date of POSIX seconds, ``2026-01-15`` (how reports print a forecast)."""
    return to_datetime(seconds).strftime("%Y-%m-%d") if math.isfinite(seconds) else ""


def file_stamp(seconds: float) -> str:
    """Basic ISO 8601 for a file name, ``20260115T083000Z`` (module doc)."""
    return to_datetime(round(float(seconds))).strftime("%Y%m%dT%H%M%SZ")


def sample_timestamps(start: float, times) -> list[str]:
    """The :data:`COLUMN` values of a record starting at ``start`` (POSIX s) with sample times
    ``times`` [s] from its first sample, to the microsecond."""
    base = to_datetime(start)
    us = np.rint(np.asarray(times, dtype=float) * 1e6).astype(np.int64)
    stamps = np.datetime64(base.replace(tzinfo=None), "us") + us.astype("timedelta64[us]")
    return [s + "Z" for s in np.datetime_as_string(stamps, unit="us")]


def record_timestamp(source, column: str | None = None) -> str | None:
    """A record's timestamp: the value of its timestamp column in the first data row.

    Parameters
    ----------
    source
        The record's bytes, or the path of its CSV file (only its first lines are read).
    column
        The column to read; default the first of :data:`COLUMNS` the header has.

    Returns
    -------
    str or None
        The cell's text as written (parse it with :func:`parse_timestamp`); ``None`` when the
        header has no such column or there is no data row.
    """
    if isinstance(source, bytes | bytearray):
        head = bytes(source[:1 << 16])
    else:
        with open(Path(source), "rb") as fh:
            head = fh.read(1 << 16)
    lines = [ln for ln in head.decode("utf-8-sig", errors="replace").splitlines() if ln.strip()]
    if len(lines) < 2:
        return None
    header, row = (next(csv.reader(io.StringIO(ln), skipinitialspace=True)) for ln in lines[:2])
    header = [h.strip() for h in header]
    names = [column] if column is not None else list(COLUMNS)
    for name in names:
        if name in header and header.index(name) < len(row):
            return row[header.index(name)].strip()
    return None
