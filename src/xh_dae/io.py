"""Safe output: files appear complete or not at all, and inputs are never overwritten.

Every file xh-dae writes goes to a temporary file in the destination directory first and is
renamed into place (``os.replace`` is atomic on POSIX). Output directories are created fresh;
an existing non-empty directory is only written into with ``force=True``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import UsageError


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if callable(getattr(o, "to_dict", None)):  # e.g. a pressure card in a parameter set
        return o.to_dict()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_json(obj, indent: int | None = 2) -> str:
    """Serialise ``obj`` to JSON, converting NumPy scalars/arrays; NaN becomes ``null``."""
    return json.dumps(_nan_to_none(obj), indent=indent, default=_json_default, allow_nan=False)


def _nan_to_none(o):
    if isinstance(o, float | np.floating):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, dict):
        return {str(k): _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_nan_to_none(v) for v in o]
    if isinstance(o, np.ndarray):
        return [_nan_to_none(v) for v in o.tolist()]
    return o


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, protect: tuple[Path, ...] = ()):
    """Yield a temporary path next to ``path``; rename it onto ``path`` if the block succeeds.

    Parameters
    ----------
    path
        Final destination.
    protect
        Input files that must never be overwritten; writing onto one raises
        :class:`~xh_dae.errors.UsageError`.
    """
    path = Path(path)
    for p in protect:
        if Path(p).exists() and path.resolve() == Path(p).resolve():
            raise UsageError(f"refusing to overwrite the input file {p}",
                             "choose a different output path")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text: str, protect: tuple[Path, ...] = ()) -> Path:
    """Atomically write ``text`` to ``path``."""
    with atomic_path(path, protect) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path, obj, protect: tuple[Path, ...] = ()) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    return write_text(path, to_json(obj) + "\n", protect)


def write_csv(path, df, protect: tuple[Path, ...] = (), **kwargs) -> Path:
    """Atomically write a pandas DataFrame as CSV (no index, full float precision)."""
    kwargs.setdefault("index", False)
    kwargs.setdefault("float_format", "%.12g")
    with atomic_path(path, protect) as tmp:
        df.to_csv(tmp, **kwargs)
    return Path(path)


def save_figure(fig, path, protect: tuple[Path, ...] = (), **kwargs) -> Path:
    """Atomically save a Matplotlib figure (format from the suffix of ``path``)."""
    path = Path(path)
    kwargs.setdefault("dpi", 120)
    kwargs.setdefault("bbox_inches", "tight")
    with atomic_path(path, protect) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
    return path


def prepare_output_dir(out: str | os.PathLike | None, *, default_root: str = "xh_out",
                       prefix: str = "run", force: bool = False) -> Path:
    """Return the directory results go to, creating it.

    Parameters
    ----------
    out
        Requested directory, or ``None`` for a fresh ``./xh_out/<prefix>-<timestamp>/``.
    force
        Allow writing into an existing non-empty directory (files are still replaced
        atomically one by one).

    Raises
    ------
    UsageError
        If ``out`` is an existing non-empty directory and ``force`` is false, or a file.
    """
    if out is None:
        root = Path(default_root)
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        for i in range(1000):
            cand = root / (f"{prefix}-{stamp}" + (f"-{i}" if i else ""))
            try:
                cand.mkdir(parents=True, exist_ok=False)
                return cand
            except FileExistsError:
                continue
        raise UsageError(f"could not create a fresh directory under {root}", "pass --out DIR")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a directory", "choose a directory path")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UsageError(f"output directory {out} already exists and is not empty",
                         "choose a new --out directory, or pass --force to replace its files")
    out.mkdir(parents=True, exist_ok=True)
    return out
