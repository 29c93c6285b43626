r"""Measured accelerations: a CSV file checked, converted to SI and put on a uniform time grid.

A dataset is a table with a header row, read with pandas:

* a time column, ``time [s]`` (other names with ``time_col``);
* one or more acceleration channels named like the simulator's columns, ``a_y3 [m/s^2]``
  (vertical crosshead acceleration) and ``a3 [m/s^2]`` (horizontal); other names are mapped with
  ``channels={"a_y3 [m/s^2]": "accY"}`` (``--channel MODEL=CSV``), data in g with
  ``accel_units="g"`` (1 g = 9.80665 m/s²);
* optionally ``crank angle [deg]`` from a key-phasor (then no phase offset is estimated), or the
  keyphasor's pulse column itself (``keyphasor=COL``, :mod:`~xh_dae.estimation.keyphasor`: the
  crank angle of every sample from the pulses; it takes precedence over a crank-angle column);
* optionally measured cylinder pressures per sample (``pressure=COL``, ``pressure_crank_end=COL``),
  absolute, in Pa, bar or psi from the column's name (``p_head [bar]``) or ``pressure_units``.

A file written by ``xh-sim`` or ``xh-synth`` is accepted as it is (other columns are ignored).

Every problem with the data raises :class:`~xh_dae.errors.DataError` (exit code 3) with a message
that names it: empty file, wrong delimiter, missing columns (listing the columns found),
non-numeric cells (column, row and value), NaN/inf or empty cells (column and row numbers),
non-increasing or duplicate time (rows), fewer samples than one revolution. Row numbers count
data rows from 1 (the header is line 1 of the file, data row *k* is line *k* + 1).

Acceleration units: a column's own unit in its name, ``a_y3 [g]`` or ``a_y3 [m/s^2]``, is used
(``a_y3 [g]`` and ``a3 [g]`` are recognised as the model channels without a mapping); a column
without one is in ``accel_units`` (default m/s²). An explicit ``accel_units`` applies to every
channel; where it contradicts a column's unit it wins, with a warning.

Time. The time column is in seconds: a sampling rate outside :data:`~xh_dae.estimation.csv_table.RATE_RANGE` (1 kHz – 1 MHz)
is a DataError that names the rate and the unit the times are probably in (ms, µs, ...).
A uniform clock printed with limited digits (e.g. 9 significant digits at 60 s: the last digit
is 1e-7 s, 0.5 % of a 51.2-kHz interval) is recognised as such (:func:`~xh_dae.estimation.csv_table.uniform_clock`) and
replaced by the uniform clock, without a warning. Irregular sampling (intervals that differ from
the median by more than :data:`IRREGULAR_TOLERANCE` and are not such a rounding) is resampled
onto a uniform grid with the median interval by linear interpolation, with a warning (logged and
kept in :attr:`Dataset.warnings`).

Reading. A well-formed file is read by pandas' C parser straight into float64, only the columns
used (3 M rows × 3 columns in about 1 s); anything the fast path does not accept (a non-numeric
cell, NaN, an empty cell, ragged rows, a bad header, ...) is read again by the checking reader,
which names the problem (column, rows, value); both in :mod:`~xh_dae.estimation.csv_table`.

Windows. :meth:`Dataset.window` selects the revolutions a fit uses (``xh-fit --revolutions N
--start-revolution K``): revolution *k* (counted from 0) holds the samples with
:math:`kP \le t - t_0 < (k+1)P`, :math:`P` the crank period of the parameter set's speed — with a
keyphasor, the samples from pulse *k* to pulse *k* + 1 (the samples before the first and after the
last pulse, whose angles would be extrapolated, are not fitted). By
default :data:`DEFAULT_REVOLUTIONS` revolutions are fitted, so that a fit's memory and time do not
grow with the record.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import columns as C
from ..errors import DataError, UsageError
from ..physics.pressure_card import UNITS as PRESSURE_UNITS
from ..physics.pressure_card import unit_in_name
from .csv_table import check_rate, csv_reader, numeric_column, row_list, uniform_clock
from .keyphasor import Keyphasor, mean_speed

log = logging.getLogger(__name__)

#: standard gravity [m/s^2] for ``accel_units="g"``
G0 = 9.80665
#: model channels a dataset may hold: column label -> (kind, coordinate of the DAE)
MODEL_CHANNELS: dict[str, tuple[str, str]] = {
    C.A_Y3: ("acceleration", "y3"),
    C.A3: ("acceleration", "x3"),
}
#: relative deviation of a sampling interval from the median above which data are resampled
#: (unless the times are a uniform clock's rounding, :func:`uniform_clock`)
IRREGULAR_TOLERANCE = 1e-3
#: revolutions a fit uses by default (``xh-fit --revolutions``): the records of the recovery study,
#: of ``xh-synth`` and the shipped sample are 2 revolutions, fitted whole as before
DEFAULT_REVOLUTIONS = 2
#: revolutions skipped by default before the window of a keyphasor record (:meth:`Dataset.window`):
#: on a ±2 % speed swing the model driven by the measured angle missed a noise-free record by
#: 3.2, 1.3, 0.3 m/s² RMS (a_y3) on the windows from pulse 0, 1, 2 (the spline's end intervals)
KEYPHASOR_DEFAULT_START = 2
#: acceleration units in a column name, ``a_y3 [g]``
ACCEL_UNITS = {"g": "g", "m/s^2": "m/s^2", "m/s2": "m/s^2", "m/s\u00b2": "m/s^2", "m s^-2": "m/s^2"}


def channel_label(name: str) -> str:
    """The model column label for ``name``: ``"a_y3"`` or ``"a_y3 [m/s^2]"`` -> ``"a_y3 [m/s^2]"``.

    Raises
    ------
    DataError
        If ``name`` is not a model channel (the message lists the valid ones).
    """
    text = name.strip()
    for label in MODEL_CHANNELS:
        if text in (label, C.name_of(label)):
            return label
    if text in (C.CRANK_ANGLE, C.name_of(C.CRANK_ANGLE)):
        return C.CRANK_ANGLE
    raise UsageError(f"unknown model channel {name!r}",
                     "model channels are " + ", ".join(repr(k) for k in MODEL_CHANNELS)
                     + f" and {C.CRANK_ANGLE!r}")


def parse_channel_map(items) -> dict[str, str]:
    """``["a_y3=accY", ...]`` (``--channel MODEL=CSV``) -> ``{"a_y3 [m/s^2]": "accY"}``."""
    out: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--channel expects MODEL=CSV, got {item!r}",
                             "for example --channel 'a_y3 [m/s^2]=accel_vertical'")
        model, _, csv_name = item.partition("=")
        if not csv_name.strip():
            raise UsageError(f"--channel {item!r} names no CSV column", "write MODEL=CSVCOLUMN")
        out[channel_label(model)] = csv_name.strip()
    return out


@dataclass
class Dataset:
    """Accelerations on a uniform time grid, in SI units.

    Attributes
    ----------
    time : ndarray (n,)
        Sample times [s], uniform, as in the file (not shifted to 0).
    channels : dict of str to ndarray (n,)
        Model column label (``"a_y3 [m/s^2]"``) -> acceleration [m/s²].
    crank_angle : ndarray (n,) or None
        Key-phasor crank angle [rad], unwrapped (continuous), if the file had one.
    source : str
        File path (or ``"<frame>"``).
    sha256 : str or None
        SHA-256 of the file.
    columns : dict
        Model label -> the CSV column it was read from (including time and crank angle).
    accel_units : str
        ``"m/s^2"`` or ``"g"`` (as in the file; values here are always m/s²); with channels in
        different units, ``"a_y3 [m/s^2]: g, a3 [m/s^2]: m/s^2"``.
    resampled : bool
        True if irregular sampling was resampled.
    warnings : list of str
        Warnings raised while loading (also logged).
    clock : dict
        How the time grid was obtained: ``{"kind": "uniform"}`` (intervals equal within
        :data:`IRREGULAR_TOLERANCE`), ``"rounded uniform"`` (:func:`uniform_clock`, with the
        printed digits and the largest deviation) or ``"resampled"``.
    window_info : dict or None
        For a window of a record (:meth:`window`): its revolutions and where it lies in the record.
    keyphasor : Keyphasor or None
        The keyphasor the crank angles came from (:mod:`~xh_dae.estimation.keyphasor`).
    pressures : dict of str to ndarray (n,)
        ``"p_head [Pa]"`` (and ``"p_crank [Pa]"``) -> measured absolute cylinder pressure [Pa].
    """

    time: np.ndarray
    channels: dict[str, np.ndarray]
    crank_angle: np.ndarray | None = None
    source: str = "<frame>"
    sha256: str | None = None
    columns: dict = field(default_factory=dict)
    accel_units: str = "m/s^2"
    resampled: bool = False
    warnings: list[str] = field(default_factory=list)
    clock: dict = field(default_factory=lambda: {"kind": "uniform"})
    window_info: dict | None = None
    keyphasor: object = None
    pressures: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.time.size)

    @property
    def dt(self) -> float:
        """Sampling interval [s]."""
        return float(self.time[1] - self.time[0])

    @property
    def sample_rate(self) -> float:
        """Sampling rate [Hz]."""
        return 1.0 / self.dt

    @property
    def duration(self) -> float:
        """Time covered by the samples, n · dt [s]."""
        return self.n * self.dt

    @property
    def channel_names(self) -> list[str]:
        return list(self.channels)

    def _copy(self, sl=slice(None), **changes) -> Dataset:
        """A copy of the samples ``sl`` (own arrays: a window does not keep the record alive)."""
        def cut(a):
            return a if sl == slice(None) else np.array(a[sl])

        fields = dict(time=cut(self.time), channels={k: cut(v) for k, v in self.channels.items()},
                      crank_angle=None if self.crank_angle is None else cut(self.crank_angle),
                      source=self.source, sha256=self.sha256, columns=dict(self.columns),
                      accel_units=self.accel_units, resampled=self.resampled, warnings=list(self.warnings),
                      clock=dict(self.clock), window_info=self.window_info, keyphasor=self.keyphasor,
                      pressures={k: cut(v) for k, v in self.pressures.items()})
        fields.update(changes)
        return Dataset(**fields)

    def select(self, names) -> Dataset:
        """A copy with only the channels ``names`` (labels or short names)."""
        labels = [channel_label(n) for n in names]
        missing = [lb for lb in labels if lb not in self.channels]
        if missing:
            raise DataError(f"channel(s) {', '.join(map(repr, missing))} not in the data",
                            "the data has " + ", ".join(map(repr, self.channels)))
        return self._copy(channels={lb: self.channels[lb] for lb in labels})

    def _pulses(self) -> np.ndarray:
        """The keyphasor's pulse times within the samples."""
        tp = self.keyphasor.pulse_times
        return tp[(tp >= self.time[0]) & (tp <= self.time[-1])]

    def _revolutions_covered(self, period: float) -> float:
        """Revolutions the samples cover: n · dt / period, or the keyphasor's pulse intervals."""
        if self.keyphasor is None:
            return self.duration / period
        return float(max(self._pulses().size - 1, 0))

    def complete_revolutions(self, period: float) -> int:
        """Whole revolutions of ``period`` [s] the samples cover (rounded down; keyphasor: between pulses)."""
        return int(math.floor(self._revolutions_covered(period) + 1e-6))

    def revolution_index(self, k: float, period: float) -> int:
        """Index of the first sample of revolution ``k`` (counted from 0): t - t0 >= k · period;
        with a keyphasor, the first sample at or after pulse ``k``."""
        if self.keyphasor is not None:
            tp = self._pulses()
            return int(np.searchsorted(self.time, tp[min(int(k), tp.size - 1)], side="left"))
        # a sample within 1e-9 of a period of the boundary belongs to the later revolution
        return int(np.searchsorted(self.time - self.time[0], k * period - 1e-9 * period, side="left"))

    def window(self, period: float, revolutions: int | str | None = None, start: int | None = None) -> Dataset:
        """The samples of revolutions ``start`` ... ``start + revolutions - 1`` (counted from 0).

        Parameters
        ----------
        period
            Crank period [s] (2π/ω of the parameter set's speed).
        revolutions
            Number of revolutions; ``"all"``: every sample from revolution ``start`` on;
            ``None`` (default): :data:`DEFAULT_REVOLUTIONS`, or everything from ``start`` when the
            record is shorter than that (a short record is fitted whole).
        start
            Revolutions skipped from the first sample (from the first pulse with a keyphasor).
            ``None`` (default): 0; with a keyphasor :data:`KEYPHASOR_DEFAULT_START` if the record
            holds that many revolutions besides the window and one more after it, so that the
            warm-up turns as measured and the window is away from the angle spline's end intervals.

        Returns
        -------
        Dataset
            A copy of the window (times as in the file), with :attr:`window_info`.

        Raises
        ------
        UsageError
            For a revolution count that is not a positive integer or ``"all"``, or a negative start.
        DataError
            If the requested revolutions are not all in the record (the message says how many
            there are).
        """
        if start is None:
            start = 0
            if self.keyphasor is not None:
                n_win = DEFAULT_REVOLUTIONS if revolutions is None else (
                    int(revolutions) if str(revolutions).strip().isdigit() else None)
                if n_win is not None and self.complete_revolutions(period) >= KEYPHASOR_DEFAULT_START + n_win + 1:
                    start = KEYPHASOR_DEFAULT_START
        if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 0:
            raise UsageError(f"--start-revolution {start!r} must be an integer >= 0",
                             "revolutions are counted from 0 (the first revolution of the record)")
        start = int(start)
        total = self.complete_revolutions(period)
        rev_text = (f"{self._revolutions_covered(period):.4g} revolutions "
                    + ("by its keyphasor" if self.keyphasor is not None else f"of {period:.6g} s")
                    + f" ({total} complete)")
        if start > 0 and start >= total:
            raise DataError(f"{self.source}: --start-revolution {start} is beyond the record: it holds "
                            f"{rev_text}, counted from 0",
                            f"choose --start-revolution 0 ... {max(total - 1, 0)}")
        default = revolutions is None
        if default:
            n_rev = DEFAULT_REVOLUTIONS if start + DEFAULT_REVOLUTIONS <= total else None
        elif isinstance(revolutions, str):
            if revolutions.strip().lower() != "all":
                try:
                    revolutions = int(revolutions)
                except ValueError:
                    raise UsageError(f"--revolutions {revolutions!r} is not a number of revolutions",
                                     "give a positive integer or 'all'") from None
                return self.window(period, revolutions, start)
            n_rev = None
        else:
            if isinstance(revolutions, bool) or int(revolutions) != revolutions or revolutions < 1:
                raise UsageError(f"--revolutions {revolutions!r} must be a positive integer or 'all'",
                                 f"e.g. --revolutions {DEFAULT_REVOLUTIONS}")
            n_rev = int(revolutions)
            if start + n_rev > total:
                raise DataError(f"{self.source}: --revolutions {n_rev} --start-revolution {start} asks for "
                                f"revolutions {start}-{start + n_rev - 1}, but the record holds {rev_text}, "
                                "counted from 0",
                                f"fit at most {max(total - start, 0)} revolutions from revolution {start}, "
                                "start earlier, or use --revolutions all")
        keyed = self.keyphasor is not None  # revolutions from pulse to pulse (keyphasor module)
        i0 = self.revolution_index(start, period) if start or keyed else 0
        i1 = self.revolution_index(start + n_rev if n_rev is not None else total, period) if keyed else (
            self.n if n_rev is None else self.revolution_index(start + n_rev, period))
        info = {"start_revolution": start, "revolutions": n_rev if n_rev is not None else "all",
                "requested": "default" if default else revolutions,
                "first_sample": i0, "samples": i1 - i0, "t_start_s": float(self.time[i0]),
                "record_samples": self.n, "record_duration_s": self.duration,
                "record_revolutions": self._revolutions_covered(period), "period_s": period}
        if i1 - i0 < 2:
            raise DataError(f"{self.source}: the window of revolutions from {start} holds {i1 - i0} sample(s)",
                            "choose an earlier --start-revolution")
        return self._copy(slice(i0, i1), window_info=info)

    def describe(self) -> dict:
        """Summary for ``fit.json``: source, checksum, samples, rate, channels, mapping, warnings."""
        out = {"source": self.source, "sha256": self.sha256, "samples": self.n,
               "sample_rate_Hz": self.sample_rate, "duration_s": self.duration,
               "t_start_s": float(self.time[0]), "channels": self.channel_names,
               "crank_angle_column": self.crank_angle is not None, "columns": dict(self.columns),
               "accel_units": self.accel_units, "resampled": self.resampled,
               "warnings": list(self.warnings), "clock": dict(self.clock)}
        if self.window_info is not None:
            out["window"] = dict(self.window_info)
        if self.keyphasor is not None:
            out["keyphasor"] = self.keyphasor.to_dict(mean_speed(self.time, self.crank_angle))
        if self.pressures:
            out["pressure_columns"] = {k: self.columns.get(k) for k in self.pressures}
        return out

    def to_frame(self) -> pd.DataFrame:
        """The data as a DataFrame with the model's column labels (SI units)."""
        cols = {C.TIME: self.time}
        if self.crank_angle is not None:
            cols[C.CRANK_ANGLE] = np.degrees(np.mod(self.crank_angle, 2 * np.pi))
        cols.update(self.channels)
        return pd.DataFrame(cols)


def _unit_in_name(name: str) -> str | None:
    """The acceleration unit in a column name, ``"a_y3 [g]"`` -> ``"g"`` (None: none recognised)."""
    m = re.search(r"\[([^\[\]]*)\]\s*$", name)
    return ACCEL_UNITS.get(m.group(1).strip()) if m else None


def load_dataset(source, *, period: float | None = None, time_col: str = C.TIME,
                 channels: Mapping[str, str] | None = None, accel_units: str | None = None,
                 use: list[str] | None = None, keyphasor: str | None = None, keyphasor_angle: float = 0.0,
                 pressure: str | None = None, pressure_crank_end: str | None = None,
                 pressure_units: str | None = None) -> Dataset:
    """Read and check an accelerometer CSV file (module doc); resample irregular sampling.

    Parameters
    ----------
    source
        Path of the CSV file, or a :class:`pandas.DataFrame` (tests, API use).
    period
        Duration of one crank revolution [s] (2π/ω from the parameter set); with it, data
        covering less than one revolution are rejected.
    time_col
        Name of the time column in the file (values in seconds).
    channels
        Model label -> CSV column name, for channels whose CSV names differ from the model's
        (``"crank angle [deg]"`` may be mapped too). Columns with the model's own names are
        picked up without a mapping, and so are ``a_y3 [g]`` and ``a3 [g]``.
    accel_units
        ``"m/s^2"`` or ``"g"`` for every channel; ``None`` (default): each column's unit from its
        name (``[g]``, ``[m/s^2]``), m/s² if it has none.
    use
        Only these model channels (labels or short names); default: every channel found.
    keyphasor, keyphasor_angle
        Column of a once-per-revolution pulse and the crank angle of its rising edges [rad]
        (:mod:`~xh_dae.estimation.keyphasor`); the crank angle of every sample follows from it.
    pressure, pressure_crank_end, pressure_units
        Columns of the measured head-end (and crank-end) cylinder pressure, absolute; their unit
        ``"Pa"``, ``"bar"`` or ``"psi"`` from the column names or ``pressure_units``.

    Returns
    -------
    Dataset

    Raises
    ------
    DataError
        For every problem listed in the module doc (exit code 3).
    """
    if accel_units is not None and accel_units not in ("m/s^2", "g"):
        raise UsageError(f"--accel-units {accel_units!r} is not supported", "use m/s^2 or g")
    mapping = {channel_label(k): v for k, v in (channels or {}).items()}
    if isinstance(source, pd.DataFrame):
        raw = source.astype(str)
        name, digest = "<frame>", None
        header = [str(c) for c in raw.columns]

        def read(cols):
            return {c: numeric_column(raw, c, name) for c in cols}
    else:
        path = Path(source)
        name = str(path)
        header, digest, read = csv_reader(path)
    # ---- which columns
    time_name = mapping.pop(C.TIME, None) or time_col
    ca_name = mapping.pop(C.CRANK_ANGLE, None)
    wanted: dict[str, str] = {}
    for label in MODEL_CHANNELS:
        in_g = f"{C.name_of(label)} [g]"
        if label in mapping:
            wanted[label] = mapping[label]
        elif label in header:
            wanted[label] = label
        elif in_g in header:
            wanted[label] = in_g
    if use is not None:
        labels = [channel_label(u) for u in use]
        wanted = {k: v for k, v in wanted.items() if k in labels}
        absent = [lb for lb in labels if lb not in wanted]
        if absent:
            raise DataError(f"{name}: missing column(s) {', '.join(map(repr, absent))}; found: "
                            + ", ".join(map(repr, header)),
                            "map a column with --channel MODEL=CSV")
    if ca_name is None and C.CRANK_ANGLE in header:
        ca_name = C.CRANK_ANGLE
    if keyphasor is not None and ca_name is not None:
        log.info("%s: crank angles from the keyphasor %r, not from the column %r", name, keyphasor, ca_name)
        ca_name = None
    extra = {k: v for k, v in ((C.KEYPHASOR, keyphasor), (C.P_HEAD, pressure), (C.P_CRANK, pressure_crank_end))
             if v is not None}
    missing = [n for n in [time_name, *wanted.values()] + ([ca_name] if ca_name else []) + list(extra.values())
               if n not in header]
    if not wanted and not missing:
        missing = [f"an acceleration channel ({' or '.join(map(repr, MODEL_CHANNELS))})"]
    if missing:
        raise DataError(f"{name}: missing column(s) {', '.join(map(repr, missing))}; found: "
                        + ", ".join(map(repr, header)),
                        "name the columns like the simulator's output, or map them with "
                        "--time-col NAME and --channel 'a_y3 [m/s^2]=CSVNAME'")
    # ---- units
    warnings: list[str] = []
    units: dict[str, str] = {}
    for label, col in wanted.items():
        own = _unit_in_name(col)
        units[label] = accel_units or own or "m/s^2"
        if accel_units is not None and own is not None and own != accel_units:
            msg = (f"{name}: column {col!r} says its unit is {own}, --accel-units says {accel_units}: "
                   f"read as {accel_units}")
            log.warning(msg)
            warnings.append(msg)
    p_units = _pressure_units(name, {k: v for k, v in extra.items() if k != C.KEYPHASOR}, pressure_units)
    # ---- numbers
    cols = read(list(dict.fromkeys([time_name, *wanted.values()] + ([ca_name] if ca_name else [])
                                   + list(extra.values()))))
    t = cols[time_name]
    data = {label: cols[col] for label, col in wanted.items()}
    aux = {label: cols[col] for label, col in extra.items()}
    ca = cols[ca_name] if ca_name else None
    del cols
    n = t.size
    if n < 2:
        raise DataError(f"{name}: only {n} data row(s)", "a fit needs at least one revolution of samples")
    # ---- time
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        i = int(bad[0])
        dup = dt[i] == 0
        what = "duplicate time" if dup else "time decreases"
        raise DataError(f"{name}: time is not strictly increasing: {what} at rows {i + 1} and {i + 2} "
                        f"({t[i]:.9g} s then {t[i + 1]:.9g} s); {bad.size} such step(s) in column "
                        f"{time_name!r}", "sort the samples by time and remove duplicate rows")
    med = float(np.median(dt))
    check_rate(1.0 / med, name, time_name)
    data = {k: v * G0 if units[k] == "g" else v for k, v in data.items()}
    dev = float(np.max(np.abs(dt - med)) / med)
    del dt
    resampled = False
    clock = {"kind": "uniform"}
    rounded = uniform_clock(t) if dev > IRREGULAR_TOLERANCE else None
    if rounded is not None:
        # a uniform clock printed with limited digits: use the clock itself
        t0, step, clock = rounded
        t = t0 + step * np.arange(n)
        log.info("%s: the time column is a uniform clock of %.9g s rounded to %s (largest deviation "
                 "%.3g s); using the uniform clock", name, step, clock["digits"], clock["max_deviation_s"])
    elif dev > IRREGULAR_TOLERANCE:
        m = math.floor((t[-1] - t[0]) / med + 1e-9) + 1
        tu = t[0] + med * np.arange(m)
        data = {k: np.interp(tu, t, v) for k, v in data.items()}
        aux = {k: np.interp(tu, t, v) for k, v in aux.items()}
        if ca is not None:
            ca = np.interp(tu, t, np.unwrap(np.radians(ca)))
            ca = np.degrees(ca)
        msg = (f"{name}: irregular sampling (intervals deviate from the median {med:.6g} s by up to "
               f"{100 * dev:.3g} %); resampled {n} samples to {m} uniform samples by linear "
               "interpolation")
        log.warning(msg)
        warnings.append(msg)
        t, n, resampled = tu, m, True
        clock = {"kind": "resampled", "max_interval_deviation": dev}
    else:
        # a uniform grid to round-off: rebuild it exactly (CSV rounding of the time column)
        t = t[0] + (t[-1] - t[0]) * np.arange(n) / (n - 1)
    theta = np.unwrap(np.radians(ca)) if ca is not None else None
    kp = None
    if keyphasor is not None:
        kp = Keyphasor.from_signal(t, aux.pop(C.KEYPHASOR), keyphasor_angle, keyphasor, name)
        theta = kp.crank_angle(t)
    pressures = {}
    for label, values in aux.items():
        bad = np.flatnonzero(values < 0)
        if bad.size:
            raise DataError(f"{name}: negative pressure {values[bad[0]]:g} {p_units[label]} in column "
                            f"{extra[label]!r} at row(s) {row_list(bad)}",
                            "pressures are absolute: add the atmospheric pressure to gauge readings "
                            "(1.01325 bar, 14.696 psi)")
        pressures[label] = values * PRESSURE_UNITS[p_units[label]]
    if period is not None:
        covered = n * (t[1] - t[0])
        if covered < period * (1 - 1e-6):
            per_rev = period / (t[1] - t[0])
            raise DataError(f"{name}: fewer samples than one revolution: {n} samples cover "
                            f"{covered:.6g} s, one revolution takes {period:.6g} s "
                            f"({per_rev:.0f} samples at {1 / (t[1] - t[0]):.6g} Hz)",
                            "record at least one full revolution (better two or more), or check "
                            "speed_rpm (--set speed_rpm=...)")
        if kp is not None:
            omega, speed = 2 * math.pi / period, float(np.mean(kp.speeds))
            if abs(speed - omega) > KEYPHASOR_SPEED_WARNING * omega:
                msg = (f"{name}: the keyphasor gives a mean speed of {speed * 30 / math.pi:.6g} rpm, the "
                       f"parameter set {omega * 30 / math.pi:.6g} rpm; the fit runs the model at its window's "
                       "measured speed (one pulse per revolution? check --keyphasor)")
                log.warning(msg)
                warnings.append(msg)
        elif theta is not None:
            slope = np.polyfit(t - t[0], theta, 1)[0]
            omega = 2 * math.pi / period
            if abs(slope - omega) > 0.01 * omega:
                msg = (f"{name}: the crank-angle column turns at {slope * 30 / math.pi:.6g} rpm, the "
                       f"parameter set at {omega * 30 / math.pi:.6g} rpm; the fit uses the measured "
                       "crank angles and the parameter set's speed (set --set speed_rpm=...)")
                log.warning(msg)
                warnings.append(msg)
    cols = {C.TIME: time_name, **{k: v for k, v in wanted.items()}}
    if ca_name:
        cols[C.CRANK_ANGLE] = ca_name
    cols.update(extra)
    kinds = set(units.values())
    unit_text = kinds.pop() if len(kinds) == 1 else ", ".join(f"{k}: {u}" for k, u in units.items())
    return Dataset(t, data, theta, name, digest, cols, unit_text, resampled, warnings, clock,
                   keyphasor=kp, pressures=pressures)


#: relative difference of the keyphasor's mean speed from the parameter set's that is warned about
KEYPHASOR_SPEED_WARNING = 0.05


def _pressure_units(name: str, columns: dict, units: str | None) -> dict:
    """The unit of every pressure column: its name's (``p_head [bar]``) or ``units``; they must agree."""
    if units is not None and units not in PRESSURE_UNITS:
        raise UsageError(f"--pressure-units {units!r} is not a pressure unit",
                         "use one of: " + ", ".join(PRESSURE_UNITS))
    out = {}
    for label, col in columns.items():
        own = unit_in_name(col)
        if own is not None and own not in PRESSURE_UNITS:
            raise DataError(f"{name}: pressure column {col!r} has an unknown unit",
                            f"name the unit as one of {', '.join(PRESSURE_UNITS)} "
                            f"('{col.split('[')[0].strip()} [bar]'), "
                            "or give --pressure-units")
        if own and units and own != units:
            raise UsageError(f"--pressure-units {units} contradicts the column {col!r}",
                             "drop --pressure-units (the column names the unit) or fix the column name")
        if not own and not units:
            raise DataError(f"{name}: pressure column {col!r} names no unit",
                             "give --pressure-units Pa|bar|psi (absolute) or name it e.g. 'p_head [bar]'")
        out[label] = own or units
    return out
