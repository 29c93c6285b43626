"""The files of ``xh-fit --batch``: finding and reading the records, writing the fleet's outputs.

The library fits items it is given (:mod:`xh_dae.estimation.batch`: a
:class:`~xh_dae.estimation.batch.FileItem` holds a file's bytes, so a worker needs no access to
the file system) and returns the rows, ``fit.json`` contents and ``fit.png`` bytes as a
:class:`~xh_dae.estimation.batch.BatchResult`. Which files a pattern matches, how their output
folders are named and where the outputs go are decisions of the application, so they are made
here, in ``cli/``: :func:`find_files` and :func:`read_items` before the fits, :func:`write_batch`
after them (the outputs are listed in :mod:`xh_dae.estimation.batch`).
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from collections.abc import Sequence
from pathlib import Path

from ..estimation.batch import BatchResult, FileItem, fleet_table
from ..io import save_figure, write_csv, write_json
from ..plotting.fit import plot_fleet


def find_files(pattern: str, exclude: Sequence[Path] = ()) -> list[Path]:
    """Files matching the glob ``pattern`` (``**`` recursive), sorted; directories skipped."""
    ex = {Path(p).resolve() for p in exclude}
    paths = sorted({Path(p) for p in glob.glob(os.path.expanduser(pattern), recursive=True)})
    return [p for p in paths if p.is_file() and p.resolve() not in ex]


def folder_names(paths: Sequence[Path]) -> list[str]:
    """One sub-folder name per file: its stem, made safe, with ``-2``, ``-3`` ... for repeats."""
    seen: dict[str, int] = {}
    out = []
    for p in paths:
        base = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(p).stem).strip("._") or "file"
        k = seen.get(base.lower(), 0) + 1
        seen[base.lower()] = k
        out.append(base if k == 1 else f"{base}-{k}")
    return out


def read_items(paths: Sequence[Path]) -> list[FileItem]:
    """The files' bytes and hashes (an unreadable file gets empty bytes: its fit reports it)."""
    items = []
    for i, (p, folder) in enumerate(zip(paths, folder_names(paths))):
        try:
            blob = Path(p).read_bytes()
        except OSError:
            blob = b""
        items.append(FileItem(i, str(p), blob, hashlib.sha256(blob).hexdigest(), folder))
    return items


def write_batch(batch: BatchResult, out: Path, extra: dict | None = None) -> dict:
    """Write ``fleet.csv``, ``fleet.png``, ``fleet.json`` and the per-file folders into ``out``.

    Returns the ``fleet.json`` content.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for r, summary, png in zip(batch.rows, batch.summaries, batch.pngs):
        if summary is None:
            continue
        d = out / r["folder"]
        d.mkdir(parents=True, exist_ok=True)
        summary = {**summary, "output_dir": str(d)}
        write_json(d / "fit.json", summary)
        if png is not None:
            with open(d / "fit.png.part", "wb") as fh:
                fh.write(png)
            os.replace(d / "fit.png.part", d / "fit.png")
    write_csv(out / "fleet.csv", fleet_table(batch.rows))
    save_figure(plot_fleet(batch.rows, title=f"xh-fit --batch {batch.pattern}"), out / "fleet.png")
    fleet = {"pattern": batch.pattern, "files": len(batch.rows), "counts": batch.counts,
             "all_ok": batch.all_ok, "exit_code": batch.exit_code, "runner": batch.runner,
             "wall_time_s": batch.wall_s, "outputs": ["fleet.csv", "fleet.png", "fleet.json"],
             "rows": list(batch.rows), **(extra or {})}
    write_json(out / "fleet.json", fleet)
    return fleet
