"""Parameter sets: built-in TOML files, user TOML files, ``--set`` overrides, validation.

A parameter-set TOML file holds flat ``key = value`` lines with the keys of
:data:`~xh_dae.parameters.schema.SPECS`, plus optional tables:

``base = "default"``
    start from a built-in set and override only the keys given (user files may be partial);
``[meta]``
    ``name``, ``description``, ``sources`` (free text);
``[bounds]``
    ``key = [lo, hi]`` bounds used by estimation;
``[pressure_card]``
    a measured pressure card (:mod:`~xh_dae.physics.pressure_card`): ``path`` (relative to the
    TOML file), optional ``units`` and ``sha256`` (of the file; a changed file is refused) — or
    the values inline, ``crank_angle_deg``, ``p_head_Pa`` and optional ``p_crank_Pa`` arrays.
"""

from __future__ import annotations

import hashlib
import logging
import tomllib
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w

from ..errors import DataError, ParameterError, UsageError
from ..physics.pressure_card import PressureCard
from .schema import SPECS, spec
from .validation import check_consistency, check_types

log = logging.getLogger(__name__)


def data_dir() -> Path:
    """The folder with the shipped data (``params/``, ``samples/``).

    Inside an installed wheel it is ``xh_dae/_data``; in a source checkout (editable install)
    it is the repository's top-level ``data/``.
    """
    pkg = resources.files("xh_dae")
    inside = Path(str(pkg)) / "_data"
    if inside.is_dir():
        return inside
    repo = Path(__file__).resolve().parents[3] / "data"
    if repo.is_dir():
        return repo
    raise FileNotFoundError("xh-dae's data folder is missing from this installation; reinstall the package")


def builtin_sets() -> list[str]:
    """Names of the built-in parameter sets (``data/params/*.toml``)."""
    return sorted(p.stem for p in (data_dir() / "params").glob("*.toml"))


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise UsageError(f"parameter file {path} does not exist",
                         "give the path of a TOML file, or a built-in set: " + ", ".join(builtin_sets())) from None
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"parameter file {path} is not valid TOML: {e}",
                             "see data/params/default.toml for the format") from None


#: optional parameter -> the parameter whose value it takes when not given
TIED_DEFAULTS = {
    "crank_end_clearance_length": "clearance_length",
    "crosshead_mass": "reciprocating_mass",
}


def resolve_defaults(values: dict) -> dict:
    """Fill optional parameters that were not given from :data:`TIED_DEFAULTS`."""
    v = dict(values)
    for k, src in TIED_DEFAULTS.items():
        if v.get(k) is None and src in v:
            v[k] = v[src]
    return v


class ParameterSet(Mapping):
    """A validated, immutable set of parameter values (SI units), with metadata and bounds.

    Behaves as a read-only ``dict`` from parameter name to value. Derived sets come from
    :meth:`updated`; every construction validates.

    Parameters
    ----------
    values
        Parameter name -> value. Every required key of ``SPECS`` must be present.
    name
        Name of the set (built-in name or file stem).
    meta
        Free-form metadata (``description``, ``sources``).
    bounds
        Parameter name -> ``(lo, hi)`` for estimation.
    """

    def __init__(self, values: Mapping, name: str = "custom", meta: Mapping | None = None,
                 bounds: Mapping | None = None):
        raw = check_types(dict(values))
        for k, s in SPECS.items():
            if s.optional:
                raw.setdefault(k, None)
        v = resolve_defaults(raw)
        check_consistency(v)
        self._raw = raw
        self._v = v
        self.name = name
        self.meta = dict(meta or {})
        self.bounds = {k: (float(lo), float(hi)) for k, (lo, hi) in (bounds or {}).items()}
        for k, (lo, hi) in self.bounds.items():
            spec(k)
            if not lo < hi:
                raise ParameterError(f"bounds for {k!r} must satisfy lo < hi, got [{lo:g}, {hi:g}]",
                                     f"write {k} = [lo, hi] with lo < hi")

    # Mapping interface
    def __getitem__(self, k):
        return self._v[k]

    def __iter__(self) -> Iterator[str]:
        return iter(self._v)

    def __len__(self) -> int:
        return len(self._v)

    def __repr__(self) -> str:
        return f"ParameterSet({self.name!r}, {len(self)} values)"

    def to_dict(self) -> dict:
        """Plain ``dict`` copy of the values."""
        return dict(self._v)

    def given(self) -> dict:
        """The values as given, before default rules: tied optional parameters are ``None``."""
        return dict(self._raw)

    def updated(self, overrides: Mapping | None = None, **kw) -> ParameterSet:
        """Return a new validated set with ``overrides`` (and keyword overrides) applied.

        Optional parameters that were not given stay tied to their default rule (for example
        ``crank_end_clearance_length`` follows ``clearance_length``).
        """
        new = dict(self._raw)
        for k, val in {**(overrides or {}), **kw}.items():
            spec(k)
            new[k] = val
        return ParameterSet(new, self.name, self.meta, self.bounds)


def load_parameter_set(source: str | Path = "default", overrides: Mapping | None = None) -> ParameterSet:
    """Load a built-in set by name or a TOML file by path, then apply ``overrides``.

    Parameters
    ----------
    source
        A built-in name (``"default"``, ``"hydrogen"``, see :func:`builtin_sets`) or a path to a
        TOML file. A file may name a ``base`` set and override only some keys.
    overrides
        Values that win over the file (``--set`` on the command line).

    Raises
    ------
    ParameterError
        Unknown key, bad value, locked mechanism, ... (exit code 2).
    UsageError
        Unknown built-in name or missing file.
    """
    src = str(source)
    path = Path(src)
    if path.suffix.lower() != ".toml" and not path.exists():
        names = builtin_sets()
        if src not in names:
            raise UsageError(f"unknown parameter set {src!r}",
                             "use one of the built-in sets " + ", ".join(names) + " or a path to a .toml file")
        path = data_dir() / "params" / f"{src}.toml"
    doc = _read_toml(path)
    base = doc.pop("base", None)
    card_doc = doc.pop("pressure_card", None)
    meta = doc.pop("meta", {})
    bounds = doc.pop("bounds", {})
    values: dict = {}
    b_bounds: dict = {}
    if base is not None:
        if base == path.stem and path.parent == data_dir() / "params":
            raise ParameterError(f"built-in set {base!r} names itself as its base", "remove the base key")
        parent = load_parameter_set(base)
        values = parent.given()
        b_bounds = dict(parent.bounds)
        meta = {**parent.meta, **meta}
    for k, v in doc.items():
        if isinstance(v, dict):
            raise ParameterError(f"unknown table [{k}] in {path}", "allowed tables are [meta] and [bounds]")
        if k not in SPECS:
            e = None
            try:
                spec(k)
            except ParameterError as err:
                e = err
            raise ParameterError(f"unknown parameter {k!r} in {path}", e.hint if e else None)
        values[k] = v
    if card_doc is not None:
        values["pressure_card"] = _card_from_toml(card_doc, path)
    if overrides:
        for k, v in overrides.items():
            spec(k)
            values[k] = v
    for k, b in bounds.items():
        if not (isinstance(b, list) and len(b) == 2):
            raise ParameterError(f"bounds for {k!r} in {path} must be [lo, hi]", f"write {k} = [lo, hi]")
    return ParameterSet(values, name=meta.get("name", path.stem), meta=meta, bounds={**b_bounds, **bounds})


def _card_from_toml(doc, toml_path: Path):
    """The :class:`~xh_dae.physics.pressure_card.PressureCard` of a ``[pressure_card]`` table (module doc)."""
    if isinstance(doc, str):
        doc = {"path": doc}
    if not isinstance(doc, dict):
        raise ParameterError(f"pressure_card in {toml_path} must be a table",
                             'write [pressure_card] with path = "card.csv"')
    if "path" in doc:
        card_path = Path(doc["path"])
        if not card_path.is_absolute():
            card_path = toml_path.parent / card_path
        card = PressureCard.from_csv(card_path, doc.get("units"))
        want = doc.get("sha256")
        if want and want != card.file_sha256:
            raise DataError(f"pressure card {card_path} has changed since {toml_path} was written "
                            f"(sha256 {card.file_sha256[:12]}..., recorded {str(want)[:12]}...)",
                            "restore the original card, or delete the sha256 line to accept the new one")
        return card
    if "crank_angle_deg" in doc and "p_head_Pa" in doc:
        h = hashlib.sha256(repr((doc["crank_angle_deg"], doc["p_head_Pa"], doc.get("p_crank_Pa"))).encode())
        return PressureCard.from_arrays(doc["crank_angle_deg"], doc["p_head_Pa"], doc.get("p_crank_Pa"), "Pa",
                                        source=f"{toml_path} [pressure_card]", file_sha256=h.hexdigest())
    raise ParameterError(f"[pressure_card] in {toml_path} needs path = \"FILE.csv\" or the arrays "
                         "crank_angle_deg and p_head_Pa", 'write path = "card.csv" (relative to the TOML file)')


def parse_assignment(text: str) -> tuple[str, object]:
    """Parse ``KEY=VALUE`` from ``--set`` into a typed (key, value) pair.

    Numbers accept any Python float syntax (``2e-4``); booleans ``true``/``false``; choices
    their names.
    """
    if "=" not in text:
        raise UsageError(f"--set expects KEY=VALUE, got {text!r}", "for example --set subsidence=2e-4")
    k, _, raw = text.partition("=")
    k, raw = k.strip(), raw.strip()
    s = spec(k)
    if s.kind == "card":
        raise UsageError(f"--set {k}=... is not supported", "give the card with --pressure-card FILE.csv")
    if s.kind == "bool":
        low = raw.lower()
        if low in ("true", "1", "yes", "on"):
            return k, True
        if low in ("false", "0", "no", "off"):
            return k, False
        raise ParameterError(f"--set {k}={raw}: expected true or false", f"write --set {k}=true")
    if s.kind == "choice":
        return k, raw
    try:
        return k, float(raw)
    except ValueError:
        raise ParameterError(f"--set {k}={raw}: {raw!r} is not a number [{s.unit}]",
                             f"write a number in {s.unit}, e.g. --set {k}=1.5e-4") from None


def _toml_key(key: str) -> str:
    """``key`` as a TOML key: bare if it can be, else a quoted and escaped string."""
    return tomli_w.dumps({key: True}).removesuffix(" = true\n")


def _toml_value(value: bool | str | float) -> str:
    """A scalar as a TOML literal; strings are escaped by tomli-w (quotes, backslashes,
    newlines and other control characters), floats keep their ``repr`` digits."""
    return tomli_w.dumps({"v": value}).removeprefix("v = ").removesuffix("\n")


def to_toml(ps: ParameterSet, card_path: str | None = None) -> str:
    """The resolved values of ``ps`` as a TOML document that :func:`load_parameter_set` reads back.

    Written next to every result (``params.toml``) so that a run can be reproduced with
    ``--params params.toml``. One ``key = value`` line per given parameter with its unit as a
    comment, then ``[bounds]`` as ``key = [lo, hi]``, the pressure card and ``[meta]`` (its
    strings, lists and nested tables; an entry TOML cannot hold is left out). A pressure card is
    written as a ``[pressure_card]`` table: its file (``card_path`` if given, e.g. a copy next to
    the TOML file, else its source) with the units
    and the file's SHA-256, or its values inline when it was not read from a file. Every key and
    string is written by tomli-w, so any string (a multi-line description, quotes, non-ASCII)
    reads back unchanged; the layout is written here because tomli-w has no comments and puts
    each array element on its own line.
    """
    def number_or_text(v):
        return v if isinstance(v, bool | str) else float(v)

    lines = [f"# resolved parameter set {str(ps.name)!r} written by xh-dae (SI units)"]
    for k, v in ps.items():
        if v is None or SPECS[k].kind == "card":
            continue
        unit = SPECS[k].unit
        lines.append(f"{_toml_key(k)} = {_toml_value(number_or_text(v))}" + (f"  # [{unit}]" if unit else ""))
    if ps.bounds:
        lines += ["", "[bounds]"] + [f"{_toml_key(k)} = [{_toml_value(float(lo))}, {_toml_value(float(hi))}]"
                                     for k, (lo, hi) in ps.bounds.items()]
    card = ps.get("pressure_card")
    if card is not None:
        lines += ["", "[pressure_card]", f"# {card}, {'double' if card.double_acting else 'single'}-acting"]
        if card_path is not None or (card.source and card.file_sha256 and Path(card.source).is_file()):
            lines += [f"path = {_toml_value(str(card_path or Path(card.source).resolve()))}",
                      f"units = {_toml_value(card.units)}", f"sha256 = {_toml_value(card.file_sha256)}"]
            if card_path is not None and card.source:
                lines.append(f"# copied from {card.source}")
        else:
            arr = lambda a: "[" + ", ".join(repr(float(x)) for x in a) + "]"  # noqa: E731
            lines += [f"crank_angle_deg = {arr(np.degrees(card.theta))}", f"p_head_Pa = {arr(card.p_head)}"]
            if card.double_acting:
                lines.append(f"p_crank_Pa = {arr(card.p_crank)}")
    meta = {k: v for k, v in ps.meta.items() if _writable(v)}
    if meta:  # last: tomli-w writes nested tables as [meta.x] sections after the keys
        lines += ["", tomli_w.dumps({"meta": meta}).rstrip("\n")]
    return "\n".join(lines) + "\n"


def _writable(value) -> bool:
    """Whether tomli-w can write ``value`` (a metadata entry set in code may hold e.g. ``None``,
    which TOML has no literal for; such an entry is left out of ``params.toml``)."""
    try:
        tomli_w.dumps({"v": value})
    except (TypeError, ValueError):
        return False
    return True
