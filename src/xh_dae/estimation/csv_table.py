r"""Reading a record's CSV table: the fast path, the checking reader, the clock and the rate.

A well-formed file is read by pandas' C parser straight into float64, only the columns used
(:func:`read_fast`: 3 M rows × 3 columns in about 1 s, after :func:`stream_check` has confirmed
a plain, regular file); anything that path does not accept is read again by
:func:`read_text_table`, which names the problem (column, rows, value), and every column goes
through :func:`numeric_column`. :func:`uniform_clock` recognises a uniform clock printed with
limited digits; :func:`check_rate` rejects a time column that is not in seconds. Rules and
messages: :mod:`xh_dae.estimation.dataset`, which uses this module.
"""

from __future__ import annotations

import codecs
import csv
import hashlib
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError

_MAX_LISTED = 8
_EPS = np.finfo(float).eps
#: sampling rates [Hz] an accelerometer record may have; outside, the time column is in other units
RATE_RANGE = (1e3, 1e6)


def sha256_of(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def row_list(idx, limit: int = _MAX_LISTED) -> str:
    idx = [int(i) + 1 for i in idx]
    text = ", ".join(str(i) for i in idx[:limit])
    if len(idx) > limit:
        text += f", ... ({len(idx)} rows)"
    return text


#: likely units of a time column whose rate is out of range: name, factor to seconds
_TIME_UNITS = (("ms", 1e-3), ("\u00b5s", 1e-6), ("ns", 1e-9), ("min", 60.0), ("h", 3600.0))


def check_rate(rate: float, name: str, time_name: str) -> None:
    """DataError if the sampling rate is outside :data:`RATE_RANGE`, naming the likely unit."""
    lo, hi = RATE_RANGE
    if lo <= rate <= hi:
        return
    msg = (f"{name}: the time column {time_name!r} gives a sampling rate of {rate:.6g} Hz (interval "
           f"{1 / rate:.6g}), outside the {lo / 1e3:g} kHz - {hi / 1e6:g} MHz of accelerometer records")
    for unit, factor in _TIME_UNITS:
        if lo <= rate / factor <= hi:
            fix = f"divide it by {round(1 / factor)}" if factor < 1 else f"multiply it by {factor:g}"
            raise DataError(f"{msg}: the times look like {unit} ({rate / factor:.6g} Hz if they are)",
                            f"write the time column in seconds ({fix})")
    raise DataError(msg, "the time column must be in seconds; check that it is the time (--time-col NAME)")


def _print_quantum(t: np.ndarray) -> tuple[np.ndarray, str]:
    """The last printed digit's unit of every value of ``t`` (a bound valid for both ``%.Ng`` and
    ``%.Nf`` printing): ``max(10^-J, 10^(e - D + 1))`` with ``J`` the most decimals and ``D`` the
    most significant digits any value needs, ``e`` the value's decimal exponent."""
    a = np.abs(t)
    decimals = np.full(a.size, 0, dtype=np.int64)
    todo = np.nonzero(a > 0)[0]
    for j in range(18):
        x = a[todo] * 10.0 ** j
        ok = np.abs(x - np.rint(x)) <= 4 * _EPS * x
        decimals[todo[ok]] = j
        todo = todo[~ok]
        if not todo.size:
            break
    decimals[todo] = 17  # not a short decimal: printed at full precision
    exp10 = np.floor(np.log10(np.where(a > 0, a, 1.0))).astype(np.int64)
    J = int(decimals.max())
    D = int(np.max(np.where(a > 0, exp10 + decimals + 1, 0)))
    q = np.maximum(10.0 ** -J, 10.0 ** (exp10 - D + 1))
    return q, f"{D} significant digits ({J} decimals)"


def uniform_clock(t: np.ndarray) -> tuple[float, float, dict] | None:
    r"""Is ``t`` a uniform clock :math:`t_0 + k\,\Delta t` rounded to the printed digits?

    The line is fitted by least squares and its intercept centred between the extreme residuals;
    the times are accepted as the rounding of that clock when every residual is at most half a
    unit of the value's last printed digit (:func:`_print_quantum`), plus the uncertainty of the
    fitted line (:math:`2q/\sqrt n`, q the largest unit) and float round-off.

    Returns
    -------
    (t0, dt, info) or None
        The clock and ``{"kind": "rounded uniform", "digits", "max_deviation_s",
        "half_unit_s"}``; None if the times are not such a rounding (truly irregular).
    """
    n = t.size
    if n < 3:
        return None
    k = np.arange(n, dtype=float)
    kc = k - (n - 1) / 2
    tm = float(np.mean(t))
    step = float(np.dot(kc, t - tm) / np.dot(kc, kc))
    r = t - (tm + step * kc)
    shift = 0.5 * (float(r.max()) + float(r.min()))
    r -= shift
    t0 = tm + shift - step * (n - 1) / 2
    q, digits = _print_quantum(t)
    tol = 0.5 * q + 2 * float(q.max()) / math.sqrt(n) + 8 * _EPS * np.abs(t)
    if not (step > 0 and np.all(np.abs(r) <= tol)):
        return None
    return t0, step, {"kind": "rounded uniform", "digits": digits, "max_deviation_s": float(np.max(np.abs(r))),
                      "half_unit_s": float(0.5 * q.max()), "dt_s": step}


def csv_reader(path: Path):
    """Header, SHA-256 and a column reader of a CSV file.

    The file is streamed once (SHA-256, NUL bytes, UTF-8, the header line). A well-formed file's
    columns are then read by pandas' C parser as float64, only those asked for; whatever that
    path does not accept is read by the checking reader (:func:`read_text_table`,
    :func:`numeric_column`), which raises the DataError naming the problem.
    """
    checked = stream_check(path)
    if checked is None:  # something unusual: the checking reader finds and names it
        raw = read_text_table(path)
        return [str(c) for c in raw.columns], sha256_of(path), lambda cols: {c: numeric_column(raw, c, str(path))
                                                                            for c in cols}
    header, digest = checked

    def read(cols):
        fast = read_fast(path, cols)
        if fast is not None:
            return fast
        raw = read_text_table(path)
        return {c: numeric_column(raw, c, str(path)) for c in cols}

    return header, digest, read


def stream_check(path: Path) -> tuple[list[str], str] | None:
    """(header, SHA-256) of a file the fast reader may read; None to leave it to the checking reader.

    The file is streamed once in 4 MB chunks: the SHA-256, no NUL bytes, valid UTF-8, a header
    row of unique, non-empty names separated by commas, at least one data row, no quotes after
    the header and every non-blank line with as many commas as the header (pandas' C parser
    with ``usecols`` would accept ragged rows silently).
    """
    h = hashlib.sha256()
    dec = codecs.getincrementaldecoder("utf-8-sig")()
    pending = b""  # bytes before the header line is complete
    header: list[str] | None = None
    commas = 0
    carry, carry_blank = 0, True  # commas and blankness of the unterminated line so far
    has_data = False
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 22), b""):
                h.update(chunk)
                if b"\x00" in chunk:
                    return None
                dec.decode(chunk)
                if header is None:
                    pending += chunk
                    text = pending.lstrip()
                    if b"\n" not in text:
                        continue
                    line, _, chunk = text.partition(b"\n")
                    pending = b""
                    try:
                        line_text = line.decode("utf-8-sig").rstrip("\r")
                        header = [c.strip() for c in next(csv.reader([line_text], skipinitialspace=True))]
                    except (UnicodeDecodeError, csv.Error, StopIteration):
                        return None
                    if "," not in line_text or len(set(header)) != len(header) or "" in header:
                        return None
                    commas = len(header) - 1
                b = np.frombuffer(chunk, dtype=np.uint8)
                if not b.size:
                    continue
                if np.any(b == 34):  # a quote in the data: the checking reader handles quoting
                    return None
                nl = np.flatnonzero(b == 10)
                cpos = np.flatnonzero(b == 44)
                regular = _regular_lines(nl, cpos, commas, carry)
                if regular is not None:  # every line of the chunk has its commas
                    has_data = has_data or nl.size > 0
                    carry = regular
                    carry_blank = (carry_blank if nl.size == 0 else True) and not chunk[nl[-1] + 1 if nl.size
                                                                                          else 0:].strip()
                    continue
                counts = np.bincount(np.searchsorted(nl, cpos), minlength=nl.size + 1)
                counts[0] += carry
                starts = np.concatenate([[0], nl + 1])
                for k in np.flatnonzero(counts[:nl.size] != commas):
                    blank = not chunk[starts[k]:nl[k]].strip() and (k > 0 or carry_blank)
                    if counts[k] != 0 or not blank:
                        return None
                has_data = has_data or bool(np.any(counts[:nl.size] == commas))
                tail = chunk[starts[-1]:]
                carry = int(counts[-1])
                carry_blank = (carry_blank if nl.size == 0 else True) and not tail.strip()
            dec.decode(b"", final=True)
    except (OSError, UnicodeDecodeError):
        return None
    if header is None:
        return None
    if carry != commas and (carry != 0 or not carry_blank):  # the last, unterminated line
        return None
    has_data = has_data or (carry == commas and not carry_blank)
    return (header, h.hexdigest()) if has_data else None


def _regular_lines(nl: np.ndarray, cpos: np.ndarray, m: int, carry: int) -> int | None:
    """Commas of the unterminated last line if every line ending in this chunk has ``m`` commas
    (the first one ``carry`` of them before the chunk) and the last at most ``m``; else None
    (a blank or ragged line: counted line by line)."""
    lines = nl.size
    j0 = m - carry
    if lines == 0 or j0 < 0 or cpos.size < j0 + m * (lines - 1):
        return None
    if (j0 and cpos[j0 - 1] > nl[0]) or (j0 < cpos.size and cpos[j0] < nl[0]):
        return None
    block = cpos[j0:j0 + m * (lines - 1)].reshape(lines - 1, m)
    if np.any(block[:, 0] < nl[:-1]) or np.any(block[:, -1] > nl[1:]):
        return None
    tail = cpos[j0 + m * (lines - 1):]
    if tail.size > m or (tail.size and tail[0] < nl[-1]):
        return None
    return int(tail.size)


def read_fast(path: Path, cols) -> dict[str, np.ndarray] | None:
    """Columns ``cols`` as float64 by pandas' C parser; None if it fails or a value is not finite."""
    wanted = set(cols)
    try:
        df = pd.read_csv(path, sep=",", usecols=lambda c: str(c).strip() in wanted, dtype=np.float64,
                         engine="c", encoding="utf-8-sig", skipinitialspace=True, skip_blank_lines=True)
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError):
        return None
    df.columns = [str(c).strip() for c in df.columns]
    if set(df.columns) != wanted or len(df) == 0:
        return None
    out = {c: df[c].to_numpy(dtype=np.float64) for c in cols}
    if not all(np.all(np.isfinite(v)) for v in out.values()):
        return None
    return out


def read_text_table(path: Path) -> pd.DataFrame:
    """The CSV as a DataFrame of strings (header checked; parsing errors -> DataError)."""
    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except FileNotFoundError:
        raise DataError(f"data file {path} does not exist", "give the path of a CSV file") from None
    except IsADirectoryError:
        raise DataError(f"{path} is a directory, not a CSV file", "give the path of a CSV file") from None
    except OSError as e:
        raise DataError(f"cannot read {path}: {e.strerror or e}", "check the path and permissions") from None
    try:
        text = blob.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataError(f"{path} is not a UTF-8 text file (byte {e.start}: {blob[e.start:e.start + 1]!r})",
                        "export the data as a comma-separated text file") from None
    if "\x00" in text:
        raise DataError(f"{path} contains NUL bytes: not a CSV text file",
                        "export the data as a comma-separated text file")
    if not text.strip():
        raise DataError(f"{path}: empty file", "the file must have a header row and data rows")
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    if "," not in first:
        for sep, label in ((";", "semicolon"), ("\t", "tab"), ("|", "vertical bar")):
            if sep in first:
                raise DataError(f"{path}: wrong delimiter: the header {first.strip()!r} is separated by "
                                f"{label}s ({sep!r}), expected commas",
                                "save the file as comma-separated values (CSV)")
        if len(first.split()) > 1:
            raise DataError(f"{path}: wrong delimiter: the header {first.strip()!r} is separated by "
                            "spaces, expected commas", "save the file as comma-separated values (CSV)")
    try:
        df = pd.read_csv(io.StringIO(text), sep=",", dtype=str, keep_default_na=False,
                         skipinitialspace=True, skip_blank_lines=True, quoting=csv.QUOTE_MINIMAL)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file", "the file must have a header row and data rows") from None
    except (pd.errors.ParserError, ValueError, csv.Error) as e:
        raise DataError(f"{path}: not a well-formed CSV table: {str(e).strip()}",
                        "every row needs as many comma-separated fields as the header") from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise DataError(f"{path}: the file has a header but no data rows",
                        "record at least one full revolution of samples")
    dups = sorted({c for c in df.columns if list(df.columns).count(c) > 1})
    if dups:
        raise DataError(f"{path}: duplicate column name(s) {', '.join(map(repr, dups))}",
                        "give every column a unique name")
    return df


def numeric_column(raw: pd.DataFrame, col: str, name: str) -> np.ndarray:
    """Column ``col`` as floats; non-numeric, empty, NaN and infinite cells raise DataError."""
    s = raw[col]
    if isinstance(s, pd.DataFrame):  # duplicate names in a frame passed directly
        raise DataError(f"{name}: duplicate column name {col!r}", "give every column a unique name")
    text = s.astype(str).str.strip()
    empty = (text == "") | text.str.lower().isin(["nan", "na", "n/a", "null", "none", "<na>"])
    vals = pd.to_numeric(text.where(~empty, "nan"), errors="coerce").to_numpy(dtype=float)
    nonnum = np.isnan(vals) & ~empty.to_numpy()
    if nonnum.any():
        idx = np.nonzero(nonnum)[0]
        first = text.iloc[int(idx[0])]
        raise DataError(f"{name}: non-numeric value {first[:40]!r} in column {col!r} at row(s) "
                        f"{row_list(idx)}", "every data cell must be a number (decimal point '.')")
    bad = ~np.isfinite(vals)
    if bad.any():
        idx = np.nonzero(bad)[0]
        kinds = sorted({"empty" if empty.iloc[i] and text.iloc[i] == "" else
                        ("NaN" if np.isnan(vals[i]) else "inf") for i in idx[:100]})
        raise DataError(f"{name}: NaN/inf ({'/'.join(kinds)}) in column {col!r} at row(s) {row_list(idx)}",
                        "remove or repair those rows (gaps in the data cannot be fitted)")
    return vals
