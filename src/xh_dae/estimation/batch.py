r"""Batch fits of a fleet (``xh-fit --batch 'DIR/*.csv'``): one fit per file, in parallel on Dask.

Every file matched by the pattern (sorted; ``**`` recurses) is fitted with the same settings,
one fit per task of :class:`~xh_dae.parallel.PointRunner` (``workers``: a local cluster of that
many processes, ``0``/``1`` serially in this process; ``scheduler``: an existing cluster). The
point function :func:`fit_file` gets the file's *bytes* and their SHA-256 (a :class:`FileItem`),
so workers need no access to the files, and it returns the file's table row, its ``fit.json``
content and its ``fit.png`` as bytes. Finding and reading the files and writing the outputs are
the application's (:mod:`xh_dae.cli.batch_files`); this module fits and keeps the checkpoint.
The fits are the same code on the same input in every process, so serial and parallel batches
give the same numbers.

A bad file does not stop the batch: its row gets a status and the error message.

======================  =====================================================================
status                  meaning
======================  =====================================================================
``ok``                  converged (including the χ² check) and identifiable
``not converged``       the optimiser did not converge, or the fit does not explain the data
                        (reduced χ² above ``chi2_max``)
``unidentifiable``      converged, but an interval is wider than the bounds or the Jacobian is
                        rank deficient
``bad data``            the file could not be used (:class:`~xh_dae.errors.DataError`: malformed
                        CSV, missing columns, NaN, too short, ...)
``solver failure``      the model could not be simulated (:class:`~xh_dae.errors.SolverError`)
``error``               another error of the fit (e.g. a parameter error)
``failed``              the task itself failed (an unexpected exception, a lost worker)
======================  =====================================================================

Outputs in the batch's output directory (:func:`xh_dae.cli.batch_files.write_batch`, from a
:class:`BatchResult`; the table is :func:`fleet_table`):

* ``fleet.csv`` — one row per file: file, SHA-256, status, converged, identifiable, for every
  estimate its value, standard error and 95 % interval with units in the headers
  (``subsidence [m]``, ``subsidence stderr [m]``, ``subsidence ci95 lo [m]``,
  ``subsidence ci95 hi [m]``, ``subsidence ci method``), the reduced χ², the wall time of the fit
  and the error message;
* ``fleet.csv`` also has ``timestamp [UTC]`` when a file has a ``timestamp [UTC]`` column (its
  first row, the record's time; ``xh-synth --timestamp``), for ``xh-report trend``;
* ``fleet.png`` — the subsidence with its 95 % interval per file, files without an estimate
  marked (:func:`~xh_dae.plotting.fit.plot_fleet`);
* ``<file stem>/fit.json`` (and ``fit.png``) per file with an estimate, as a single ``xh-fit``
  run writes them;
* ``fleet.json`` — the summary: pattern, counts per status, where it ran, wall time, the rows.

Resume. A batch with an output directory keeps every finished fit in ``OUT/fleet.ckpt``
(:func:`batch_checkpoint`, a :class:`~xh_dae.parallel.Checkpoint`: flushed and fsync-ed per fit)
until its outputs are written, so a batch stopped by a kill, a reboot or a lost cluster loses no
finished fit. The fits are matched by file name *and* SHA-256 (a changed file is fitted again),
and the file is tied to the package version and the batch's resolved configuration (another
configuration's fits are refused, never mixed). ``--resume`` fits only the files not in it;
``--restart`` discards it; a plain rerun over it is refused, so no finished fit is lost by
mistake.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import logging
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .._version import __version__, version_string
from ..errors import EXIT_NOT_CONVERGED, EXIT_OK, DataError, SolverError, XhError
from ..parallel import Checkpoint, PointRunner
from ..physics.kinematics import crank_speed
from ..plotting.fit import plot_fit
from ..timestamps import format_timestamp, parse_timestamp, record_timestamp
from . import fit
from .dataset import load_dataset
from .parameters import GAIN_SIGMA, MODEL_NUISANCE

log = logging.getLogger(__name__)

STATUSES = ("ok", "not converged", "unidentifiable", "bad data", "solver failure", "error", "failed")
#: the statuses of files that have estimates
FITTED = ("ok", "not converged", "unidentifiable")


@dataclass
class BatchSettings:
    """Everything a fit needs besides the file (picklable: shipped to the workers).

    Attributes
    ----------
    params
        The :class:`~xh_dae.parameters.ParameterSet` (starting values, bounds).
    names, bounds, bias, gain, gain_sigma, contact, rod_modes, rtol, warmup, compiled
        As :func:`xh_dae.estimation.fit`.
    options
        :class:`~xh_dae.estimation.OptimiserOptions` (its ``workers`` is ignored: each fit runs
        in one process).
    time_col, channel_map, accel_units, use
        As :func:`~xh_dae.estimation.load_dataset`.
    revolutions, start_revolution
        The fitted window of every file, as :func:`xh_dae.estimation.fit`.
    plots
        Render ``fit.png`` for every fitted file.
    log_level
        Level of the ``xh_dae`` logger while a fit runs (WARNING keeps the progress bar clean).
    configuration
        The resolved configuration recorded in every ``fit.json``.
    """

    params: object
    names: list
    bounds: dict = field(default_factory=dict)
    bias: bool = True
    gain: bool = True
    gain_sigma: float | None = GAIN_SIGMA
    contact: tuple = MODEL_NUISANCE
    rod_modes: int = 4
    rtol: float = 1e-8
    warmup: int = 1
    compiled: object = "auto"
    options: object = None
    time_col: str = "time [s]"
    channel_map: dict = field(default_factory=dict)
    accel_units: str | None = None
    use: list | None = None
    revolutions: object = None
    start_revolution: int = 0
    plots: bool = True
    log_level: int = logging.WARNING
    configuration: dict = field(default_factory=dict)


@dataclass
class FileItem:
    """One file of the batch: its name as matched, its bytes and their SHA-256."""

    index: int
    path: str
    data: bytes
    sha256: str
    folder: str


@contextlib.contextmanager
def _xh_log_level(level: int):
    logger = logging.getLogger("xh_dae")
    old = logger.level
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.setLevel(old)


def fit_summary(result, data, params, configuration: dict, data_file: str) -> dict:
    """What ``fit.json`` holds (single ``xh-fit`` runs and every file of a batch): the result,
    the exit code, the data file and its SHA-256, the resolved configuration and parameters."""
    summary = result.to_dict()
    summary.update({
        "exit_code": EXIT_OK if result.ok else EXIT_NOT_CONVERGED,
        "data_file": data_file,
        "data_sha256": data.sha256,
        "configuration": {**configuration, "channels": data.channel_names},
        "parameters": params.to_dict(),
        "parameter_bounds": {k: list(v) for k, v in params.bounds.items()},
        "xh_dae_version": __version__,
        "versions": version_string(),
    })
    return summary


def status_of(result) -> str:
    """``ok``, ``not converged`` or ``unidentifiable`` for a finished fit."""
    if not result.converged:
        return "not converged"
    return "ok" if result.identifiable else "unidentifiable"


def _row(item: FileItem, status: str, error: str = "", result=None, wall: float = float("nan")) -> dict:
    row = {"index": item.index, "file": item.path, "sha256": item.sha256, "status": status,
           "converged": bool(result.converged) if result is not None else False,
           "identifiable": bool(result.identifiable) if result is not None else False,
           "folder": item.folder if result is not None else "", "estimates": {},
           "chi2_reduced": float(result.chi2_reduced) if result is not None else float("nan"),
           "wall_s": wall, "error": error}
    if result is not None:
        row["estimates"] = {k: {"value": e.value, "stderr": e.stderr, "ci95": list(e.ci95), "unit": e.unit,
                                "ci95_method": e.ci95_method, "ci95_open": list(e.ci95_open)}
                            for k, e in result.estimates.items()}
    return row


def fit_file(task: tuple[BatchSettings, FileItem]) -> dict:
    """Fit one file (the Dask point function; module doc).

    Returns
    -------
    dict
        ``row`` (the fleet table's row as a dict), ``summary`` (``fit.json``, or ``None``) and
        ``png`` (``fit.png`` bytes, or ``None``). Errors of the data or the fit become the row's
        status and message; anything else propagates (recorded by the runner as ``failed``).
    """
    settings, item = task
    t0 = time.perf_counter()
    with _xh_log_level(settings.log_level), tempfile.TemporaryDirectory(prefix="xh_batch_") as tmp:
        local = Path(tmp) / (Path(item.path).name or "data.csv")
        local.write_bytes(item.data)

        def named(e: Exception) -> str:  # messages name the file as matched, not the temporary copy
            return str(e).replace(str(local), item.path)

        try:
            period = 2 * math.pi / crank_speed(settings.params)
            data = load_dataset(local, period=period, time_col=settings.time_col,
                                channels=settings.channel_map or None, accel_units=settings.accel_units,
                                use=settings.use)
            for w in data.warnings:
                log.warning("%s", str(w).replace(str(local), item.path))
            opts = settings.options
            if opts is not None and opts.workers:
                opts = copy.copy(opts)
                opts.workers = None
            result = fit(data, settings.params, settings.names, bounds=settings.bounds, bias=settings.bias,
                         gain=settings.gain, gain_sigma=settings.gain_sigma, contact=settings.contact,
                         rod_modes=settings.rod_modes, rtol=settings.rtol, warmup=settings.warmup,
                         compiled=settings.compiled, options=opts, revolutions=settings.revolutions,
                         start_revolution=settings.start_revolution)
            if not result.fitted:
                raise SolverError("the model could not be simulated at any point the fit tried",
                                  "check the parameter set (--set) and the bounds (--bounds)")
        except DataError as e:
            return {"row": _row(item, "bad data", named(e), wall=time.perf_counter() - t0), "summary": None,
                    "png": None}
        except SolverError as e:
            return {"row": _row(item, "solver failure", named(e), wall=time.perf_counter() - t0),
                    "summary": None, "png": None}
        except XhError as e:
            return {"row": _row(item, "error", named(e), wall=time.perf_counter() - t0), "summary": None,
                    "png": None}
        summary = fit_summary(result, data, settings.params, settings.configuration, item.path)
        summary["dataset"] = {**summary.get("dataset", {}), "file": item.path}
        png = None
        if settings.plots:
            buf = io.BytesIO()
            plot_fit(result).savefig(buf, format="png", dpi=120, bbox_inches="tight")
            png = buf.getvalue()
            summary["figures"] = ["fit.png"]
        status = status_of(result)
        err = "" if status == "ok" else result.message if status == "not converged" else \
            "; ".join(m for m in result.identifiability.get("messages", []) if "not identifiable" in m
                      or "rank deficient" in m)
        return {"row": _row(item, status, err, result, time.perf_counter() - t0), "summary": summary, "png": png}


@dataclass
class BatchResult:
    """Rows of the fleet (in the order of the files) and where the batch ran."""

    pattern: str
    rows: list
    runner: dict
    wall_s: float
    summaries: list = field(default_factory=list)
    pngs: list = field(default_factory=list)

    @property
    def counts(self) -> dict:
        out = {s: 0 for s in STATUSES}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return {k: v for k, v in out.items() if v}

    @property
    def all_ok(self) -> bool:
        return all(r["status"] == "ok" for r in self.rows)

    @property
    def exit_code(self) -> int:
        return EXIT_OK if self.all_ok else EXIT_NOT_CONVERGED


#: the checkpoint's name in the batch's output directory (module doc, "Resume")
CHECKPOINT = "fleet.ckpt"


def _task_key(task: tuple[BatchSettings, FileItem]) -> str:
    """A fit's checkpoint key: the file as matched and its SHA-256 (a changed file is fitted again)."""
    return f"{task[1].path}|{task[1].sha256}"


def batch_checkpoint(out: Path, settings: BatchSettings, resume: bool = False, restart: bool = False) -> Checkpoint:
    """The checkpoint of a batch writing to ``out`` (module doc, "Resume").

    Its context is the package version and a hash of ``settings.configuration`` without
    ``workers`` (serial and parallel fits give the same numbers, so a batch may resume on another
    number of workers).

    Raises
    ------
    xh_dae.parallel.CheckpointError
        A stopped batch's checkpoint exists and neither ``resume`` nor ``restart`` is set, both
        are, or it belongs to another version or configuration.
    """
    cfg = {k: v for k, v in settings.configuration.items() if k != "workers"}
    text = json.dumps(cfg, sort_keys=True, default=str)
    context = f"xh-dae {__version__} configuration {hashlib.sha256(text.encode()).hexdigest()[:16]}"
    return Checkpoint.start(Path(out) / CHECKPOINT, context, key=_task_key, resume=resume, restart=restart)


def run_batch(items: Sequence[FileItem], settings: BatchSettings, workers: int | None = None, scheduler=None,
              progress: Callable[[int, int], None] | None = None, pattern: str = "",
              checkpoint: Checkpoint | None = None) -> BatchResult:
    """Fit every file of ``items`` (serially or on Dask, see :class:`~xh_dae.parallel.PointRunner`);
    ``checkpoint`` (:func:`batch_checkpoint`): skip the fits it holds and add every new one."""
    t0 = time.perf_counter()
    with PointRunner(workers=workers, scheduler=scheduler) as runner:
        results = runner.map(fit_file, [(settings, it) for it in items], progress=progress, checkpoint=checkpoint)
        where = runner.describe()
    rows, summaries, pngs = [], [], []
    for it, pr in zip(items, results):
        if pr.ok:
            row = pr.value["row"]
            # a fit from the checkpoint: its place and folder in this run's list (files may have been added)
            row.update(index=it.index, folder=it.folder if row["folder"] else "")
            rows.append(row)
            summaries.append(pr.value["summary"])
            pngs.append(pr.value["png"])
        else:
            log.warning("%s: the fit task failed: %s", it.path, pr.error)
            rows.append(_row(it, "failed", pr.error or "unknown error", wall=pr.seconds))
            summaries.append(None)
            pngs.append(None)
    for r in rows:
        if r["status"] != "ok":
            log.warning("%s: %s%s", r["file"], r["status"], f": {r['error']}" if r["error"] else "")
    _add_timestamps(items, rows, summaries)
    return BatchResult(pattern, rows, where, time.perf_counter() - t0, summaries, pngs)


def _add_timestamps(items: Sequence[FileItem], rows: list, summaries: list) -> None:
    """Each file's record time (its ``timestamp [UTC]`` column, first row; :mod:`xh_dae.timestamps`)
    as ``row["timestamp"]`` and ``fit.json["dataset"]["timestamp"]``, normalised to UTC; left out
    when the file has none or it is not ISO 8601 (logged), so fleets without timestamps are as before."""
    for it, row, summary in zip(items, rows, summaries):
        text = record_timestamp(it.data) if it.data else None
        stamp = ""
        if text:
            try:
                stamp = format_timestamp(parse_timestamp(text), 6)
            except ValueError as e:
                log.warning("%s: timestamp column: %s", it.path, e)
        if stamp:
            row["timestamp"] = stamp
            if summary is not None:
                summary["dataset"] = {**summary.get("dataset", {}), "timestamp": stamp}


def fleet_table(rows: Sequence[dict]):
    """The ``fleet.csv`` table (module doc): one row per file, units in the headers."""
    names: list[tuple[str, str]] = []
    for r in rows:
        for k, e in r["estimates"].items():
            if (k, e["unit"]) not in names:
                names.append((k, e["unit"]))
    recs = []
    for r in rows:
        rec = {"file": r["file"], "sha256": r["sha256"], "status": r["status"], "converged": r["converged"],
               "identifiable": r["identifiable"]}
        if any(q.get("timestamp") for q in rows):  # records with a timestamp column (xh-synth --timestamp)
            rec["timestamp [UTC]"] = r.get("timestamp", "")
        for k, unit in names:
            e = r["estimates"].get(k)
            u = f" [{unit}]"
            rec[f"{k}{u}"] = e["value"] if e else np.nan
            rec[f"{k} stderr{u}"] = e["stderr"] if e else np.nan
            rec[f"{k} ci95 lo{u}"] = e["ci95"][0] if e else np.nan
            rec[f"{k} ci95 hi{u}"] = e["ci95"][1] if e else np.nan
            rec[f"{k} ci method"] = (e["ci95_method"] + (" (open)" if any(e["ci95_open"]) else "")) if e else ""
        rec["reduced chi2 [-]"] = r["chi2_reduced"]
        rec["wall time [s]"] = r["wall_s"]
        rec["fit dir"] = r["folder"]
        rec["error"] = r["error"]
        recs.append(rec)
    return pd.DataFrame(recs)
