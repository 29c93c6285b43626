"""Fits of many records as time series: read fit outputs, each record's time and its group.

Inputs (``xh-report trend DIR...``): an ``xh-fit --batch`` output folder (its ``fleet.csv``, one
point per row), an ``xh-fit`` output folder or a ``fit.json`` file (one point). A point is the
fitted subsidence with its 95 % interval, the fit's status (``ok``, ``not converged``, ...) and the
data file the fit names.

Where a record's time comes from (``--timestamp-from``; :mod:`xh_dae.timestamps`):

==================  ===========================================================================
``auto`` (default)  ``fleet.csv``'s ``timestamp [UTC]``, else ``fit.json``'s
                    ``dataset.timestamp``, else the data file's timestamp column
``fleet[:COLUMN]``  a column of ``fleet.csv`` (default ``timestamp [UTC]``)
``column[:NAME]``   the data file's column ``NAME`` (default ``timestamp [UTC]`` or
                    ``timestamp``), its first data row; the file must still be where the fit
                    read it (as named, from the current directory or beside the input folder)
                    and have the SHA-256 the fit recorded
``name[:REGEX]``    the data file's name matched by ``REGEX`` (its group ``ts``, else its first
                    group, else the whole match; default
                    :data:`~xh_dae.timestamps.NAME_PATTERN`)
==================  ===========================================================================

Series (``--group-by``): ``none`` (one series), ``dir`` (one per input argument),
``name:REGEX`` (the group ``group``, else the first group, else the whole match of the data
file's name), ``fleet:COLUMN`` or ``column:NAME`` (the value in ``fleet.csv`` or in the data
file's first row). Every problem is a :class:`~xh_dae.errors.DataError` (exit code 3) naming the
input and the fix.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from ..errors import DataError, UsageError
from ..timestamps import COLUMN, COLUMNS, NAME_PATTERN, parse_timestamp, record_timestamp
from .batch import status_of

log = logging.getLogger(__name__)

TIMESTAMP_SOURCES = ("auto", "fleet", "column", "name")
GROUP_SOURCES = ("none", "dir", "name", "fleet", "column")


@dataclass
class SeriesPoint:
    """One fitted record (module doc). Values in metres, time in POSIX seconds (NaN: unknown)."""

    source: str
    data_file: str
    sha256: str
    status: str
    value: float
    lo: float
    hi: float
    input_dir: str
    fleet: dict = field(default_factory=dict)
    fit_json: dict | None = None
    time: float = math.nan
    group: str = ""

    @property
    def has_estimate(self) -> bool:
        return all(math.isfinite(v) for v in (self.value, self.lo, self.hi)) and self.hi > self.lo


@dataclass(frozen=True)
class Source:
    """A parsed ``--timestamp-from`` / ``--group-by`` value: its kind and argument."""

    kind: str
    arg: str | None = None
    pattern: re.Pattern | None = None


def parse_source(text: str, option: str, kinds: Sequence[str]) -> Source:
    """``KIND[:ARG]`` of ``option``; a regex argument is compiled (a bad one: exit 3)."""
    kind, sep, arg = str(text).partition(":")
    kind = kind.strip()
    if kind not in kinds:
        raise UsageError(f"{option} {text!r}: unknown source {kind!r}", "use one of: " + ", ".join(
            f"{k}[:...]" if k in ("fleet", "column", "name") else k for k in kinds))
    arg = arg if sep else None
    if kind in ("none", "dir", "auto") and arg:
        raise UsageError(f"{option} {text!r}: {kind} takes no argument", f"write {option} {kind}")
    if kind == "name" and arg is None and option == "--group-by":
        raise UsageError(f"{option} name needs a regular expression",
                         "e.g. --group-by 'name:^(?P<group>[^_]+)_' (the part of the file name before '_')")
    pattern = None
    if kind == "name":
        try:
            pattern = re.compile(arg if arg is not None else NAME_PATTERN)
        except re.error as e:
            raise DataError(f"{option} {text!r}: the regular expression does not parse: {e}",
                            "check the brackets and escapes (quote the option in the shell)") from None
    return Source(kind, arg, pattern)


# ------------------------------------------------------------------------------ reading inputs
def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"{path}: cannot read it as JSON ({e})", "give a fit.json written by xh-fit") from None


def _point_from_fit_json(path: Path, input_dir: str, name: str = "subsidence") -> SeriesPoint:
    doc = _read_json(path)
    if "estimates" not in doc or "data_file" not in doc:
        raise DataError(f"{path} is not an xh-fit result (no 'estimates' or 'data_file')",
                        "give fit.json files written by xh-fit, or xh-fit --batch output folders")
    e = doc["estimates"].get(name)
    if e is None:
        raise DataError(f"{path}: the fit did not estimate {name}", f"fit {name} (xh-fit --fit {name},...)")
    lo, hi = (e.get("ci95") or [None, None])[:2]
    status = status_of(SimpleNamespace(converged=bool(doc.get("converged")),
                                       identifiable=bool(doc.get("identifiable"))))
    return SeriesPoint(str(path), str(doc.get("data_file", "")), str(doc.get("data_sha256", "")), status,
                       _float(e.get("value")), _float(lo), _float(hi), input_dir, fit_json=doc)


def _points_from_fleet(folder: Path, name: str = "subsidence") -> list[SeriesPoint]:
    path = folder / "fleet.csv"
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, ValueError, pd.errors.ParserError) as e:
        raise DataError(f"{path}: cannot read it as CSV ({e})", "give a folder written by xh-fit --batch") from None
    need = ["file", "status", f"{name} [m]", f"{name} ci95 lo [m]", f"{name} ci95 hi [m]"]
    missing = [c for c in need if c not in df.columns]
    if missing and list(df.columns[:3]) == ["file", "sha256", "status"] and len(df) and \
            not (df["status"].isin(("ok", "not converged", "unidentifiable"))).any():
        missing = []  # a fleet without a single estimate: every row is a failure, kept as such
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(map(repr, missing))}; found: "
                        + ", ".join(map(repr, df.columns)), "give a folder written by xh-fit --batch")
    pts = []
    for i, rec in enumerate(df.to_dict("records")):
        fit_json = None
        sub = rec.get("fit dir", "")
        if sub and (folder / sub / "fit.json").is_file():
            fit_json = _read_json(folder / sub / "fit.json")
        pts.append(SeriesPoint(f"{path} row {i + 1}", rec["file"], rec.get("sha256", ""), rec["status"],
                               _float(rec.get(f"{name} [m]")), _float(rec.get(f"{name} ci95 lo [m]")),
                               _float(rec.get(f"{name} ci95 hi [m]")), str(folder), fleet=rec, fit_json=fit_json))
    return pts


def read_points(inputs: Sequence[str | Path]) -> list[SeriesPoint]:
    """The points of every input (module doc), in the order given.

    Raises
    ------
    DataError
        An input that does not exist or is neither a batch folder, an xh-fit folder nor a fit.json.
    """
    pts: list[SeriesPoint] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir() and (p / "fleet.csv").is_file():
            pts += _points_from_fleet(p)
        elif p.is_dir() and (p / "fit.json").is_file():
            pts.append(_point_from_fit_json(p / "fit.json", str(p)))
        elif p.is_file() and p.suffix.lower() == ".json":
            pts.append(_point_from_fit_json(p, str(p.parent)))
        elif not p.exists():
            raise DataError(f"{p} does not exist", "give xh-fit --batch output folders or fit.json files")
        else:
            raise DataError(f"{p} is neither an xh-fit --batch output folder (fleet.csv) nor an xh-fit output "
                            "(fit.json)", "give the --out folder of xh-fit --batch, or fit.json files")
    if not pts:
        raise DataError("the inputs hold no fits", "give xh-fit --batch output folders or fit.json files")
    return pts


# ------------------------------------------------------------------------------ data files
def data_path(pt: SeriesPoint) -> Path:
    """The data file of ``pt`` as the fit read it: as named (from the current directory), else
    beside the input folder or inside it; its SHA-256 must be the one the fit recorded."""
    named = Path(pt.data_file)
    here = Path(pt.input_dir)
    tried = [named] if named.is_absolute() else [named, here.parent / named, here / named.name,
                                                 here.parent / named.name]
    for cand in tried:
        if cand.is_file():
            if pt.sha256:
                h = hashlib.sha256()
                with open(cand, "rb") as fh:
                    for chunk in iter(lambda: fh.read(1 << 22), b""):
                        h.update(chunk)
                if h.hexdigest() != pt.sha256:
                    raise DataError(f"{cand} has changed since it was fitted (SHA-256 {h.hexdigest()[:12]}..., "
                                    f"the fit recorded {pt.sha256[:12]}...; {pt.source})",
                                    "restore the fitted file, or take the times from --timestamp-from name:REGEX")
            return cand
    raise DataError(f"the data file {pt.data_file!r} of {pt.source} is not found (tried "
                    + ", ".join(str(c) for c in dict.fromkeys(tried)) + ")",
                    "run from the directory xh-fit ran in, or use --timestamp-from name:REGEX")


def _name_match(pattern: re.Pattern, name: str, group: str) -> str | None:
    m = pattern.search(name)
    if m is None:
        return None
    if group in pattern.groupindex:
        return m.group(group)
    return m.group(1) if pattern.groups else m.group(0)


def _parse(text: str, where: str, hint: str) -> float:
    try:
        return parse_timestamp(text)
    except ValueError as e:
        raise DataError(f"{where}: {e}", hint) from None


def timestamp_of(pt: SeriesPoint, src: Source) -> float:
    """The record time of ``pt`` (POSIX s) from ``src`` (module doc)."""
    base = Path(pt.data_file).name
    if src.kind == "name":
        text = _name_match(src.pattern, base, "ts")
        if text is None:
            raise DataError(f"{pt.source}: the file name {base!r} does not match --timestamp-from name:"
                            f"{src.pattern.pattern}", "give a regular expression that finds the timestamp, e.g. "
                                                      r"'name:(\d{4}-\d{2}-\d{2})'")
        return _parse(text, f"{pt.source}: the timestamp {text!r} found in the file name {base!r}",
                      "make the expression's group 'ts' catch the whole timestamp (ISO 8601)")
    if src.kind in ("fleet", "auto") and pt.fleet:
        col = src.arg or COLUMN
        text = str(pt.fleet.get(col, "")).strip()
        if text:
            return _parse(text, f"{pt.source}, column {col!r}", f"write ISO 8601 timestamps into {col!r}")
        if src.kind == "fleet":
            why = "is empty" if col in pt.fleet else "does not exist"
            raise DataError(f"{pt.source}: the fleet.csv column {col!r} {why}",
                            "records made with xh-synth --timestamp carry one; else use --timestamp-from name:REGEX")
    elif src.kind == "fleet":
        raise DataError(f"{pt.source}: --timestamp-from fleet needs an xh-fit --batch folder (fleet.csv)",
                        "use --timestamp-from column or name:REGEX for fit.json inputs")
    if src.kind == "auto" and pt.fit_json:
        text = (pt.fit_json.get("dataset") or {}).get("timestamp")
        if text:
            return _parse(str(text), f"{pt.source}: fit.json dataset.timestamp", "refit the record")
    # the data file's column
    try:
        path = data_path(pt)
    except DataError as e:
        if src.kind == "auto":
            raise DataError(f"no timestamp for {pt.source}: fleet.csv and fit.json have none and {e.message}",
                            "use --timestamp-from name:REGEX (the time in the file names) or make the records with "
                            "a 'timestamp [UTC]' column") from None
        raise
    text = record_timestamp(path, src.arg)
    if text is None:
        names = src.arg or " or ".join(map(repr, COLUMNS))
        raise DataError(f"{path}: no timestamp column {names} with a first data row ({pt.source})",
                        "give the column with --timestamp-from column:NAME, or use --timestamp-from name:REGEX")
    return _parse(text, f"{path}, timestamp column, first data row", "write ISO 8601 timestamps, e.g. 2026-01-15T08:00Z")


def group_of(pt: SeriesPoint, src: Source) -> str:
    """The series of ``pt`` from ``src`` (module doc); ``""`` for ``none``."""
    if src.kind == "none":
        return ""
    if src.kind == "dir":
        return pt.input_dir
    base = Path(pt.data_file).name
    if src.kind == "name":
        g = _name_match(src.pattern, base, "group")
        if g is None:
            raise DataError(f"{pt.source}: the file name {base!r} does not match --group-by name:"
                            f"{src.pattern.pattern}", "give a regular expression every file name matches")
        return g
    if src.kind == "fleet":
        if not pt.fleet:
            raise DataError(f"{pt.source}: --group-by fleet needs an xh-fit --batch folder (fleet.csv)",
                            "use --group-by name:REGEX or column:NAME for fit.json inputs")
        if src.arg not in pt.fleet:
            raise DataError(f"{pt.source}: fleet.csv has no column {src.arg!r}",
                            "name an existing column, e.g. --group-by fleet:machine")
        return str(pt.fleet[src.arg])
    text = record_timestamp(data_path(pt), src.arg)
    if text is None:
        raise DataError(f"{pt.data_file}: no column {src.arg!r} with a first data row ({pt.source})",
                        "name an existing column of the data files")
    return text


def resolve(points: Sequence[SeriesPoint], timestamp: Source, group: Source) -> list[SeriesPoint]:
    """Set every point's time and group. Points without an estimate keep NaN when their time
    cannot be found (they are only listed); for the others a missing time is an error."""
    for pt in points:
        try:
            pt.time = timestamp_of(pt, timestamp)
        except DataError:
            if pt.has_estimate:
                raise
            log.info("%s: no timestamp (the fit has no estimate either)", pt.source)
        pt.group = group_of(pt, group)
    return list(points)
