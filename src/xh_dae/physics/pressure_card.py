r"""A measured cylinder-pressure card: pressure over one revolution, periodic in the crank angle.

A *pressure card* replaces the four-phase polytropic cycle of :mod:`~xh_dae.physics.gas` by
pressures given as a table over the crank angle (what a monitoring system records): when a
parameter set carries one (key ``pressure_card``), :func:`~xh_dae.physics.gas.cylinder_pressures`
returns the card's pressures, so the gas force, rod load, jump angles, their AD sensitivities and
the DAE all use it through the one gas-force code path.

The card file (CSV, one header line, ``#`` lines are comments)::

    crank angle [deg], p_head [Pa], p_crank [Pa]

``p_crank`` (crank-end chamber) is required for a double-acting parameter set and refused for a
single-acting one. Pressures are absolute. Their unit is ``Pa``, ``bar`` or ``psi``: from the
column headers (``p_head [bar]``), from ``units`` (``--pressure-units``), or both if they agree;
a header without a unit (``p_head``) takes ``units`` (default Pa).

Crank angle: the model's θ in degrees (θ = 0 at the head-end side, the README's convention; with
subsidence the head-end dead centre is at θ_H = −asin(d/(l+r)), slightly before 0), taken
modulo 360. The angles must increase strictly, cover at most one revolution (last − first < 360;
a last row exactly 360° after the first that repeats the first row's pressures is dropped) and
close it within one step (first + 360 − last ≤ the largest step between rows). A card from −180
to 179.9 is as good as one from 0 to 359.9.

Interpolation: periodic and linear. The card is extended by one point on either side (the last
point one revolution earlier, the first one later) and evaluated at θ mod 2π: NumPy through
``np.interp``, CasADi through a ``'linear'`` :func:`casadi.interpolant` on the same extended grid.
Its derivative ∂p/∂θ is piecewise constant (what the jump-angle sensitivities see through AD).

Compiled code: the card's values are constants in the DAE's expression graph, so the generated C
and its hash (:mod:`~xh_dae.solvers.compile`) differ per card — one compiled library per card,
compiled once and cached like any other. Passing 2 × 3600 values as IDAS parameters would have
made every residual and sensitivity call carry them; a card changes rarely (once per run).

Errors (:class:`~xh_dae.errors.DataError`, exit code 3) name the row as ``data row N`` (1-based,
the header not counted) and the file line it is on.
"""

from __future__ import annotations

import functools
import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from ..backend import is_symbolic
from ..errors import DataError, UsageError
from ..io import atomic_path

TWO_PI = 2.0 * math.pi

#: pressure units a card may be given in -> factor to Pa
UNITS = {"Pa": 1.0, "bar": 1.0e5, "psi": 6894.757293168361}

ANGLE_COLUMN = "crank angle [deg]"
#: most crank-angle bins of a card built from samples (:meth:`PressureCard.from_samples`): 0.25 deg
MAX_SAMPLE_BINS = 1440
HEAD, CRANK = "p_head", "p_crank"


def _unit_name(text: str) -> str | None:
    """Canonical unit name of ``text`` (case-insensitive), or None if not a known unit."""
    for u in UNITS:
        if text.strip().lower() == u.lower():
            return u
    return None


def unit_in_name(column: str) -> str | None:
    """The unit in brackets of a column name, canonical if known (``"p_head [bar]"`` -> ``"bar"``).

    Returns None if the name has no brackets; an unknown unit is returned as written (not in
    :data:`UNITS`), for the caller's message.
    """
    if "[" not in column:
        return None
    text = column[column.index("[") + 1:column.rindex("]")] if "]" in column else ""
    return _unit_name(text) or text


@dataclass(frozen=True, eq=False)
class PressureCard:
    """Head-end (and crank-end) pressure over one revolution [Pa], periodic in the crank angle.

    Build it with :meth:`from_csv` or :meth:`from_arrays` (they validate); equal cards (same
    angles and pressures) compare and hash equal, so a card can be part of a cache key.

    Attributes
    ----------
    theta
        Crank angles [rad] in [0, 2π), strictly increasing.
    p_head, p_crank
        Head-end and crank-end pressures [Pa]; ``p_crank`` is None for a single-acting card.
    source
        The file it was read from (None if built from arrays).
    units
        The unit the file gave the pressures in.
    file_sha256
        SHA-256 of the file's bytes (None if built from arrays).
    """

    theta: np.ndarray
    p_head: np.ndarray
    p_crank: np.ndarray | None = None
    source: str | None = None
    units: str = "Pa"
    file_sha256: str | None = None

    # ---- construction ---------------------------------------------------------------
    @classmethod
    def from_arrays(cls, angle_deg, p_head, p_crank=None, units: str = "Pa", *, source=None,
                    file_sha256=None, lines=None, label: str | None = None) -> PressureCard:
        """A validated card from crank angles [deg] and pressures [``units``] (module doc).

        Parameters
        ----------
        angle_deg, p_head, p_crank
            One value per row; ``p_crank`` optional (double-acting).
        units
            ``"Pa"``, ``"bar"`` or ``"psi"`` (absolute).
        source, file_sha256
            Provenance, recorded in the results.
        lines
            File line number of each row (for messages); default: no line numbers.
        label
            What messages call the card (default: its source).

        Raises
        ------
        DataError
            NaN, negative pressure, non-increasing angle, not one revolution (exit code 3).
        """
        unit = _unit_name(units) if isinstance(units, str) else None
        if unit is None:
            raise UsageError(f"unknown pressure unit {units!r}", "use one of: " + ", ".join(UNITS))
        where = label or (f"pressure card {source}" if source else "the pressure card")
        ang = np.asarray(angle_deg, dtype=float).ravel()
        cols = {HEAD: np.asarray(p_head, dtype=float).ravel()}
        if p_crank is not None:
            cols[CRANK] = np.asarray(p_crank, dtype=float).ravel()
        n = ang.size
        if any(c.size != n for c in cols.values()):
            raise DataError(f"{where}: the angle and pressure columns differ in length",
                            "give one crank angle and one pressure per row")

        def row(i: int) -> str:
            s = f"data row {i + 1}"
            return s + (f" (line {lines[i]})" if lines is not None else "")

        if n < 4:
            raise DataError(f"{where} has {n} data row(s); a card needs at least 4 covering one revolution",
                            "give the pressure over one full revolution, e.g. every 0.1 deg")
        for name, vals in [(ANGLE_COLUMN, ang)] + [(f"{k} [{unit}]", v) for k, v in cols.items()]:
            bad = np.flatnonzero(~np.isfinite(vals))
            if bad.size:
                raise DataError(f"{where}: {name} is not a finite number at {row(int(bad[0]))}"
                                + (f" and {bad.size - 1} more row(s)" if bad.size > 1 else ""),
                                "fill in or delete the empty/NaN cells")
        for k, v in cols.items():
            bad = np.flatnonzero(v < 0)
            if bad.size:
                raise DataError(f"{where}: negative pressure {k} = {v[bad[0]]:g} {unit} at {row(int(bad[0]))}",
                                "pressures are absolute: add the atmospheric pressure to gauge readings "
                                "(1.01325 bar, 14.696 psi)")
        step = np.diff(ang)
        bad = np.flatnonzero(step <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise DataError(f"{where}: crank angle does not increase at {row(i)} "
                            f"({ang[i - 1]:g} deg, then {ang[i]:g} deg)",
                            "sort the rows by crank angle and remove repeated angles")
        span = ang[-1] - ang[0]
        if span >= 360.0:
            closing = abs(span - 360.0) <= 1e-9 * 360.0 and all(
                abs(v[-1] - v[0]) <= 1e-9 * max(abs(v[0]), 1.0) for v in cols.values())
            beyond = np.flatnonzero(ang - ang[0] >= 360.0 * (1 - 1e-12))
            i = int(beyond[0])
            if not (closing and i == n - 1):
                raise DataError(f"{where}: more than one revolution: {row(i)} at {ang[i]:g} deg is "
                                f"360 deg or more after data row 1 ({ang[0]:g} deg)",
                                "give exactly one revolution (e.g. 0 to 359.9 deg); "
                                "a closing row 360 deg after the first must repeat its pressures")
            ang = ang[:-1]
            cols = {k: v[:-1] for k, v in cols.items()}
            step = step[:-1]
        gap = ang[0] + 360.0 - ang[-1]
        if gap > step.max() * (1 + 1e-6) + 1e-9:
            raise DataError(f"{where} covers {ang[0]:g} to {ang[-1]:g} deg only, not one revolution: "
                            f"{gap:g} deg are missing before the first row (largest step {step.max():g} deg)",
                            "give the pressure over one full revolution [0, 360) deg")
        th = np.mod(np.radians(ang), TWO_PI)
        order = np.argsort(th, kind="stable")
        th = th[order]
        if np.any(np.diff(th) <= 0):  # two angles fell together modulo 360 (round-off)
            raise DataError(f"{where}: two crank angles coincide modulo 360 deg",
                            "give each crank angle of the revolution once")
        f = UNITS[unit]
        pc = cols[CRANK][order] * f if CRANK in cols else None
        return cls(th, cols[HEAD][order] * f, pc, None if source is None else str(source), unit, file_sha256)

    @classmethod
    def from_csv(cls, path, units: str | None = None) -> PressureCard:
        """Read and validate a card file (module doc).

        Parameters
        ----------
        path
            CSV file with ``crank angle [deg]``, ``p_head [unit]`` and optional ``p_crank [unit]``.
        units
            ``"Pa"``, ``"bar"`` or ``"psi"``; default: the unit in the headers, else Pa.

        Raises
        ------
        DataError
            Missing file or columns, non-numeric cells, and every check of :meth:`from_arrays`.
        UsageError
            An unknown unit, or ``units`` contradicting the headers.
        """
        path = Path(path)
        if units is not None and _unit_name(units) is None:
            raise UsageError(f"--pressure-units {units!r} is not a pressure unit",
                             "use one of: " + ", ".join(UNITS))
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise DataError(f"pressure card {path} does not exist", "give the path of a CSV file") from None
        except IsADirectoryError:
            raise DataError(f"pressure card {path} is a directory", "give the path of a CSV file") from None
        text = raw.decode("utf-8", errors="replace")
        # file line of each non-comment line: the header, then the data rows (blank lines kept
        # as rows, so that they are reported rather than silently shifting the line numbers)
        kept = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if not ln.lstrip().startswith("#")]
        lines = [i for i, _ in kept]
        try:
            df = pd.read_csv(io.StringIO("\n".join(ln for _, ln in kept)), skip_blank_lines=False, dtype=str,
                             skipinitialspace=True)
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
            raise DataError(f"pressure card {path} is not a readable CSV file: {str(e).strip()}",
                            f"write a header line '{ANGLE_COLUMN},p_head [Pa]' and one row per angle") from None
        while len(df) and df.iloc[-1].isna().all():  # trailing blank lines
            df = df.iloc[:-1]
        df.columns = [str(c).strip() for c in df.columns]
        found = ", ".join(repr(c) for c in df.columns)
        names = {}
        for c in df.columns:
            base = c[:c.index("[")].strip() if "[" in c else c
            names.setdefault(base.lower(), c)
        angle_col = names.get("crank angle")
        if angle_col is None or angle_col.replace(" ", "").lower() not in ("crankangle[deg]", "crankangle"):
            raise DataError(f"pressure card {path} has no '{ANGLE_COLUMN}' column (found {found})",
                            f"name the columns '{ANGLE_COLUMN}', 'p_head [Pa]' and, double-acting, 'p_crank [Pa]'")
        if HEAD not in names:
            raise DataError(f"pressure card {path} has no 'p_head [Pa]' column (found {found})",
                            f"name the columns '{ANGLE_COLUMN}', 'p_head [Pa]' and, double-acting, 'p_crank [Pa]'")
        header_units = set()
        for k in (HEAD, CRANK):
            c = names.get(k)
            if c is not None and "[" in c:
                u = unit_in_name(c)
                if u not in UNITS:
                    raise DataError(f"pressure card {path}: column {c!r} has an unknown unit",
                                    f"write the unit as one of {', '.join(UNITS)}, e.g. '{k} [bar]'")
                header_units.add(u)
        if len(header_units) > 1:
            raise DataError(f"pressure card {path}: the pressure columns are in different units "
                            f"({', '.join(sorted(header_units))})", "give both pressures in one unit")
        unit = _unit_name(units) if units is not None else None
        if header_units and unit is not None and header_units != {unit}:
            raise UsageError(f"--pressure-units {unit} contradicts the card's headers "
                             f"({', '.join(repr(names[k]) for k in (HEAD, CRANK) if k in names)})",
                             "drop --pressure-units (the headers name the unit) or fix the headers")
        unit = unit or (header_units.pop() if header_units else "Pa")
        rows = {}
        for key, col in (("angle", angle_col), (HEAD, names[HEAD]), (CRANK, names.get(CRANK))):
            if col is None:
                continue
            s = df[col].str.strip()
            v = pd.to_numeric(s, errors="coerce")
            bad = np.flatnonzero(v.isna().to_numpy() & s.notna().to_numpy() & (s.str.lower() != "nan").to_numpy())
            if bad.size:
                i = int(bad[0])
                raise DataError(f"pressure card {path}: {col} = {df[col].iloc[i]!r} is not a number at "
                                f"data row {i + 1} (line {lines[i + 1]})",
                                "use '.' as the decimal separator and ',' between columns")
            rows[key] = v.to_numpy(dtype=float)
        return cls.from_arrays(rows["angle"], rows[HEAD], rows.get(CRANK), unit, source=str(path.resolve()),
                               file_sha256=hashlib.sha256(raw).hexdigest(), lines=lines[1:],
                               label=f"pressure card {path}")

    @classmethod
    def from_samples(cls, theta, p_head, p_crank=None, *, bins: int | None = None,
                     label: str = "the measured pressures") -> PressureCard:
        """A card from pressures sampled at crank angles ``theta`` [rad] over any number of revolutions.

        The ensemble over the revolutions: the samples are sorted into ``bins`` equal crank-angle
        bins of [0, 2π) (default: one per sample of a revolution, at most :data:`MAX_SAMPLE_BINS`),
        and each non-empty bin becomes one card row, at the mean angle and the mean pressure of its
        samples — so that a fit's one simulated, periodic revolution is driven by the pressure the
        record shows at each angle, averaged over its revolutions (cycle-to-cycle scatter averages out).

        Parameters
        ----------
        theta
            Unwrapped or wrapped crank angles of the samples [rad].
        p_head, p_crank
            Absolute pressures [Pa] per sample; ``p_crank`` optional (double-acting).
        bins
            Number of crank-angle bins.
        label
            What messages call the pressures.

        Raises
        ------
        DataError
            Fewer than 4 non-empty bins, or any check of :meth:`from_arrays`.
        """
        th = np.asarray(theta, dtype=float).ravel()
        w = th - TWO_PI * np.floor(th / TWO_PI)
        revolutions = max((th.max() - th.min()) / TWO_PI, 1.0)
        nb = int(bins) if bins is not None else int(min(MAX_SAMPLE_BINS, max(4, th.size / revolutions)))
        j = np.minimum((w / TWO_PI * nb).astype(np.int64), nb - 1)
        count = np.bincount(j, minlength=nb)
        keep = count > 0

        def mean(v):
            return (np.bincount(j, weights=np.asarray(v, dtype=float).ravel(), minlength=nb)[keep] / count[keep])

        if np.count_nonzero(keep) < 4:
            raise DataError(f"{label}: samples at {np.count_nonzero(keep)} crank-angle bin(s) only",
                            "a pressure card needs samples over one full revolution")
        return cls.from_arrays(np.degrees(mean(w)), mean(p_head), None if p_crank is None else mean(p_crank),
                               "Pa", label=label)

    # ---- identity ---------------------------------------------------------------------
    @functools.cached_property
    def digest(self) -> str:
        """SHA-256 of the card's values (angles and pressures in SI): its identity."""
        h = hashlib.sha256()
        for a in (self.theta, self.p_head, self.p_crank):
            h.update(b"-" if a is None else np.ascontiguousarray(a, dtype="<f8").tobytes())
        return h.hexdigest()

    def __eq__(self, other) -> bool:
        return isinstance(other, PressureCard) and other.digest == self.digest

    def __hash__(self) -> int:
        return hash(self.digest)

    def __str__(self) -> str:
        src = Path(self.source).name if self.source else "arrays"
        return f"pressure card {src} ({self.theta.size} points, sha256 {self.digest[:12]})"

    def __repr__(self) -> str:
        return f"PressureCard({self.source!r}, {self.theta.size} points, {'double' if self.double_acting else 'single'}-acting)"

    @property
    def double_acting(self) -> bool:
        """True if the card has a crank-end column."""
        return self.p_crank is not None

    def to_dict(self) -> dict:
        """What identifies the card, for ``summary.json`` and ``*.truth.json``."""
        out = {"source": self.source, "file_sha256": self.file_sha256, "units": self.units,
               "values_sha256": self.digest, "points": int(self.theta.size),
               "columns": [ANGLE_COLUMN, f"{HEAD} [{self.units}]"]
               + ([f"{CRANK} [{self.units}]"] if self.double_acting else []),
               "p_head_range_Pa": [float(self.p_head.min()), float(self.p_head.max())]}
        if self.double_acting:
            out["p_crank_range_Pa"] = [float(self.p_crank.min()), float(self.p_crank.max())]
        return out

    def to_frame(self):
        """The card as a table in SI pressures: ``crank angle [deg]``, ``p_head [Pa]`` (, ``p_crank [Pa]``)."""
        cols = {ANGLE_COLUMN: np.degrees(self.theta), f"{HEAD} [Pa]": self.p_head}
        if self.double_acting:
            cols[f"{CRANK} [Pa]"] = self.p_crank
        return pd.DataFrame(cols)

    # ---- evaluation -------------------------------------------------------------------
    @functools.cached_property
    def _extended(self):
        """The periodic extension: one point before the first and one after the last (module doc)."""
        th = np.concatenate([[self.theta[-1] - TWO_PI], self.theta, [self.theta[0] + TWO_PI]])
        ext = {}
        for k, v in ((HEAD, self.p_head), (CRANK, self.p_crank)):
            if v is not None:
                ext[k] = np.concatenate([[v[-1]], v, [v[0]]])
        return th, ext

    @functools.lru_cache(maxsize=2)  # noqa: B019 - the card lives as long as the models using it
    def _interpolant(self, which: str):
        th, ext = self._extended
        return ca.interpolant(f"pressure_card_{which}_{self.digest[:16]}", "linear", [th], ext[which])

    def _eval(self, which: str, theta):
        th, ext = self._extended
        if not is_symbolic(theta):
            t = np.asarray(theta, dtype=float)
            w = t - TWO_PI * np.floor(t / TWO_PI)
            return np.interp(w, th, ext[which])
        w = theta - TWO_PI * ca.floor(theta / TWO_PI)
        f = self._interpolant(which)
        if w.numel() == 1:
            return f(w)
        shape = w.shape
        return ca.reshape(f.map(w.numel())(ca.reshape(w, 1, w.numel())), *shape)

    def pressures(self, theta):
        """Head-end and crank-end pressure [Pa] at crank angle(s) θ [rad] (NumPy or CasADi).

        Returns
        -------
        (p_head, p_crank)
            ``p_crank`` is None for a single-acting card.
        """
        p_he = self._eval(HEAD, theta)
        return p_he, (self._eval(CRANK, theta) if self.double_acting else None)


def write_card(path, angle_deg, p_head, p_crank=None, units: str = "Pa", comment: str | None = None) -> None:
    """Write a card CSV (``crank angle [deg]``, ``p_head [units]`` (, ``p_crank [units]``)) atomically."""
    unit = _unit_name(units)
    if unit is None:
        raise UsageError(f"unknown pressure unit {units!r}", "use one of: " + ", ".join(UNITS))
    f = UNITS[unit]
    cols = {ANGLE_COLUMN: np.asarray(angle_deg, dtype=float), f"{HEAD} [{unit}]": np.asarray(p_head) / f}
    if p_crank is not None:
        cols[f"{CRANK} [{unit}]"] = np.asarray(p_crank) / f
    text = pd.DataFrame(cols).to_csv(index=False, float_format="%.10g", lineterminator="\n")
    if comment:
        text = "".join(f"# {ln}\n" for ln in comment.splitlines()) + text
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
