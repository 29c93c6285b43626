"""Crank-angle segments: peak and RMS of a vibration signal per 10° of crank angle.

Commercial reciprocating-compressor monitors split the revolution into 36 segments of 10° and
set an alarm limit per segment, so that an impact expected at a rod-load reversal is judged
against its own segment and not against the quiet rest of the revolution. Segment *k* holds the
samples whose crank angle θ mod 360° lies in [10k, 10k + 10)°.

For each revolution and each segment (and over all revolutions together, revolution ``"all"``):

* ``peak`` = max |a| over the segment's samples [m/s²] (the largest magnitude, either sign);
* ``rms`` = sqrt(mean(a²)) over the same samples [m/s²] (the pooled samples of every revolution
  for ``"all"``, so a revolution with more samples in a segment weighs more).

A segment without samples (a record sampled slower than one sample per 10°) is NaN.

Limits (``--segment-limits FILE``): a CSV file with a ``segment`` column (0–35) and one column
per channel, ``<channel> limit [m/s^2]`` or ``<channel> limit [g]`` (e.g. ``a_y3 limit [m/s^2]``),
the largest peak |a| allowed in that segment; an empty cell or an absent segment has no limit.
A segment whose peak exceeds its limit is an *exceedance*.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from .. import columns as C
from ..errors import DataError

log = logging.getLogger(__name__)

#: width of one crank-angle segment [deg] and number of segments per revolution
SEGMENT_DEG = 10.0
N_SEGMENTS = 36
#: standard gravity [m/s^2] for limits given in g (the dataset loader's value)
G0 = 9.80665
#: revolution label of the rows over every revolution
ALL = "all"


def segment_index(angle_deg) -> np.ndarray:
    """Segment k of crank angles [deg]: floor((θ mod 360) / 10), in 0 … 35."""
    a = np.mod(np.asarray(angle_deg, dtype=float), 360.0)
    return np.minimum((a // SEGMENT_DEG).astype(int), N_SEGMENTS - 1)


def channel_prefix(label: str, several: bool) -> str:
    """Column prefix of a channel in the segment table: ``"a_y3 "`` when there are several, else ``""``."""
    return f"{C.name_of(label)} " if several else ""


def _peak_rms(key: np.ndarray, a: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Max |a| and RMS of ``a`` grouped by integer ``key`` in 0 … n_keys − 1 (NaN where empty)."""
    count = np.bincount(key, minlength=n_keys)
    peak = np.full(n_keys, -np.inf)
    np.maximum.at(peak, key, np.abs(a))
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.bincount(key, weights=a * a, minlength=n_keys) / count)
    empty = count == 0
    peak[empty] = np.nan
    rms[empty] = np.nan
    return peak, rms


def segment_table(angle_deg, revolution, channels: Mapping[str, np.ndarray]) -> pd.DataFrame:
    """Peak |a| and RMS per revolution and segment, then over all revolutions (module doc).

    Parameters
    ----------
    angle_deg
        Crank angle of every sample [deg] (any range; taken modulo 360).
    revolution
        Revolution of every sample (integers ≥ 0).
    channels
        Channel label (``"a_y3 [m/s^2]"``) -> samples [m/s²].

    Returns
    -------
    DataFrame
        Columns ``revolution`` (the revolution number, ``"all"`` for the overall rows),
        ``segment``, ``start [deg]``, ``end [deg]``, then per channel ``peak [m/s^2]`` and
        ``rms [m/s^2]``, prefixed by the channel name when there are several
        (``a_y3 peak [m/s^2]``). One row per revolution and segment (revolutions in increasing
        order), then the 36 ``"all"`` rows.
    """
    seg = segment_index(angle_deg)
    rev = np.asarray(revolution, dtype=int)
    if rev.shape != seg.shape or (rev.size and rev.min() < 0):
        raise ValueError("revolution must be one integer >= 0 per sample")
    revs = np.unique(rev)
    rev_pos = np.searchsorted(revs, rev)
    n_rev = revs.size
    key = rev_pos * N_SEGMENTS + seg
    k = np.arange(N_SEGMENTS)
    out = {"revolution": [int(r) for r in np.repeat(revs, N_SEGMENTS)] + [ALL] * N_SEGMENTS,
           "segment": np.concatenate([np.tile(k, n_rev), k]),
           "start [deg]": np.concatenate([np.tile(k, n_rev), k]) * SEGMENT_DEG,
           "end [deg]": (np.concatenate([np.tile(k, n_rev), k]) + 1) * SEGMENT_DEG}
    several = len(channels) > 1
    for label, a in channels.items():
        a = np.asarray(a, dtype=float)
        unit = C.unit_of(label) or "m/s^2"
        pre = channel_prefix(label, several)
        p_rev, r_rev = _peak_rms(key, a, n_rev * N_SEGMENTS)
        p_all, r_all = _peak_rms(seg, a, N_SEGMENTS)
        out[f"{pre}peak [{unit}]"] = np.concatenate([p_rev, p_all])
        out[f"{pre}rms [{unit}]"] = np.concatenate([r_rev, r_all])
    return pd.DataFrame(out)


_LIMIT_COLUMN = re.compile(r"^\s*(?P<name>.+?)\s+limit\s*\[(?P<unit>[^\]]+)\]\s*$")


def read_segment_limits(path, channels) -> dict[str, np.ndarray]:
    """Per-segment peak limits from a CSV file (module doc), in m/s².

    Parameters
    ----------
    path
        The limits file.
    channels
        Channel labels of the record (``"a_y3 [m/s^2]"``); every limit column must name one.

    Returns
    -------
    dict
        Channel label -> array of 36 limits [m/s²] (NaN: no limit in that segment).

    Raises
    ------
    DataError
        Missing or unreadable file, no ``segment`` column, no limit column, a limit column for a
        channel the record does not have, an unknown unit, a segment outside 0–35 or given
        twice, a non-numeric or negative limit (exit code 3).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"segment limits file {path} does not exist", "give the path of a CSV file with "
                        "columns 'segment' and e.g. 'a_y3 limit [m/s^2]'")
    try:
        df = pd.read_csv(path, comment="#", dtype=str, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise DataError(f"segment limits file {path} is not a readable CSV file ({e})",
                        "write one header line, then one row per segment") from None
    cols = [str(c).strip() for c in df.columns]
    df.columns = cols
    example = "columns 'segment' (0-35) and '<channel> limit [m/s^2]', e.g. 'a_y3 limit [m/s^2]'"
    if "segment" not in cols:
        raise DataError(f"segment limits file {path} has no 'segment' column; found: "
                        + ", ".join(map(repr, cols)), f"write {example}")
    names = {C.name_of(lb): lb for lb in channels}
    limit_cols: dict[str, tuple[str, float]] = {}
    for c in cols:
        if c == "segment":
            continue
        m = _LIMIT_COLUMN.match(c)
        if m is None:
            raise DataError(f"segment limits file {path}: column {c!r} is not a limit column",
                            f"name limit columns '<channel> limit [m/s^2]' or '[g]'; {example}")
        name, unit = m.group("name").strip(), m.group("unit").strip()
        if name not in names:
            raise DataError(f"segment limits file {path}: column {c!r} is for channel {name!r}, which the record "
                            "does not have", "the record's channels are " + ", ".join(map(repr, names)))
        factors = {"m/s^2": 1.0, "m/s2": 1.0, "g": G0}
        if unit not in factors:
            raise DataError(f"segment limits file {path}: column {c!r} has the unit {unit!r}",
                            "give limits in m/s^2 or g")
        limit_cols[names[name]] = (c, factors[unit])
    if not limit_cols:
        raise DataError(f"segment limits file {path} has no limit column", f"write {example}")
    seg = pd.to_numeric(df["segment"], errors="coerce").to_numpy()
    bad = np.nonzero(~np.isfinite(seg) | (seg != np.round(seg)) | (seg < 0) | (seg >= N_SEGMENTS))[0]
    if bad.size:
        raise DataError(f"segment limits file {path}: segment {df['segment'].iloc[bad[0]]!r} in data row "
                        f"{bad[0] + 1} is not an integer 0-{N_SEGMENTS - 1}",
                        f"segment k covers [10k, 10k + 10) deg of crank angle, k = 0 ... {N_SEGMENTS - 1}")
    seg = seg.astype(int)
    uniq, counts = np.unique(seg, return_counts=True)
    if (counts > 1).any():
        raise DataError(f"segment limits file {path}: segment {uniq[counts > 1][0]} is given "
                        f"{counts[counts > 1][0]} times", "give each segment once")
    out = {}
    for label, (col, factor) in limit_cols.items():
        text = df[col].fillna("").astype(str).str.strip()
        val = pd.to_numeric(text.where(text != "", "nan"), errors="coerce").to_numpy()
        wrong = np.nonzero((np.isnan(val) & (text != "").to_numpy()) | (val < 0))[0]
        if wrong.size:
            raise DataError(f"segment limits file {path}: {col!r} = {text.iloc[wrong[0]]!r} in data row "
                            f"{wrong[0] + 1} is not a limit >= 0", "give a number, or leave the cell empty for no limit")
        lim = np.full(N_SEGMENTS, np.nan)
        lim[seg] = val * factor
        out[label] = lim
    log.info("segment limits from %s: %s", path,
             ", ".join(f"{C.name_of(k)} in {int(np.isfinite(v).sum())} segments" for k, v in out.items()))
    return out


def mark_exceedances(table: pd.DataFrame, limits: Mapping[str, np.ndarray], n_channels: int) -> pd.DataFrame:
    """``table`` (:func:`segment_table`) with, per limited channel, ``limit [..]`` and ``exceeded`` columns.

    ``n_channels`` is the number of channels of the table (their columns are prefixed when > 1).
    The columns are inserted after the channel's ``rms`` column; ``exceeded`` is True where the
    segment's peak is above its limit (False where there is no limit).
    """
    out = table.copy()
    several = n_channels > 1
    for label, lim in limits.items():
        pre = channel_prefix(label, several)
        unit = C.unit_of(label) or "m/s^2"
        peak = out[f"{pre}peak [{unit}]"].to_numpy(dtype=float)
        seg_lim = lim[out["segment"].to_numpy(dtype=int)]
        pos = list(out.columns).index(f"{pre}rms [{unit}]") + 1
        out.insert(pos, f"{pre}limit [{unit}]", seg_lim)
        out.insert(pos + 1, f"{pre}exceeded", np.isfinite(seg_lim) & (peak > seg_lim))
    return out
