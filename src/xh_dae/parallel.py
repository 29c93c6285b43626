"""Run a point function over many inputs: serially, or in parallel on Dask (``dask.distributed``).

One generic runner serves parameter sweeps (one DAE solve per sweep value) and batch fits
(one fit per file)::

    results = run_points(fn, items, workers=None, scheduler=None, progress=None)

returns one :class:`PointResult` ``(ok, value, error, seconds)`` per item, **in the order of
``items``** whatever the order of completion. ``fn`` must be picklable (a module-level function
or a :func:`functools.partial` of one) and deterministic; then the values are bit-for-bit those
of a serial run: each point is computed by the same code on the same input, in a worker process
with one thread (Dask's nanny also pins ``OMP_NUM_THREADS`` etc. to 1).

Where the work runs
-------------------
``workers=0`` or ``1``
    Serially in this process; no cluster is started (also when there is only one item).
``workers=None`` (default)
    A ``LocalCluster`` sized to the machine: one worker *process* per available CPU
    (``os.sched_getaffinity``), one thread each, no dashboard, and glibc's default malloc
    behaviour (Dask's ``MALLOC_TRIM_THRESHOLD_`` is dropped: it made NumPy-heavy points ~2x slower
    in the workers than in this process).
``workers=N``
    A ``LocalCluster`` of N worker processes (at most one per item).
``scheduler="tcp://host:8786"``
    An existing cluster (``dask scheduler`` / ``dask worker``, or any deployment); ``workers`` is
    then ignored. An existing ``distributed.Client`` or cluster object is accepted too (it is not
    closed afterwards).

Starting a ``LocalCluster`` costs a few seconds, so it pays off only for per-point work of at
least ~0.1 s (DAE solves, fits). The quasi-static sweeps are vectorised over the parameter and
never need it. :class:`PointRunner` keeps one cluster for several :meth:`~PointRunner.map` calls.

Failures
--------
An exception raised by ``fn`` becomes ``PointResult(ok=False, error="TypeName: message")``;
so does a lost worker or a task Dask could not run. The other points complete regardless.

Checkpoints
-----------
``run_points(..., checkpoint=Checkpoint(path, context, key))`` appends every completed point to
``path`` as it finishes (flushed and synced), and skips the points already there, so a run that
was stopped (killed, a lost session, a power cut) resumes where it stopped: see
:class:`Checkpoint`. Only successful points are kept; a failed one is tried again.

Logging
-------
Dask's own loggers (``distributed.*``) are set to WARNING while the runner works, unless the
``xh_dae`` logger is at DEBUG (``-v`` on the command line), in which case they log at INFO.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


@dataclass
class PointResult:
    """Outcome of one point.

    Attributes
    ----------
    ok
        True if ``fn`` returned normally.
    value
        What ``fn`` returned (``None`` if it failed).
    error
        ``"ExceptionType: message"`` if it failed, else ``None``.
    seconds
        Wall time of the call in the process that ran it [s] (NaN if it never ran).
    """

    ok: bool
    value: Any
    error: str | None
    seconds: float


class CheckpointError(ValueError):
    """A checkpoint file that cannot be resumed (another run's, or not a checkpoint)."""


class Checkpoint:
    """The completed points of a run, kept in a file so that a stopped run can resume.

    Parameters
    ----------
    path
        The checkpoint file. Created (with its directory) by the first completed point.
    context
        What must be the same for stored points to be reused: e.g. the code's commit and a hash
        of the configuration. A file written with another context is refused
        (:class:`CheckpointError`), so results of two methods are never mixed.
    key
        ``key(item) -> str``, unique per item (default ``repr``). Points are matched by key, not
        by position, so a resumed run may list its items in another order.

    Notes
    -----
    The file is a sequence of pickles: a header ``{"format", "context"}``, then one
    ``(key, PointResult)`` per completed point, each flushed and ``fsync``-ed before the next
    point is reported. A record cut short by a kill is ignored when the file is read (that point
    runs again). Read only checkpoints you wrote: unpickling runs code.
    """

    FORMAT = "xh-dae point checkpoint 1"

    @classmethod
    def start(cls, path: str | os.PathLike, context: str, key: Callable[[Any], str] = repr, resume: bool = False,
              restart: bool = False) -> Checkpoint:
        """The checkpoint of a run about to start (the ``--resume``/``--restart`` rule of our scripts).

        ``resume``: reuse the stored points (the file must match ``context``); ``restart``: delete
        the file first. With neither, an existing file is an error, so that the points of a stopped
        run are never discarded by a plain rerun.

        Raises
        ------
        CheckpointError
            A stored run exists and neither flag is set, both are set, or it cannot be resumed.
        """
        if resume and restart:
            raise CheckpointError("--resume and --restart exclude each other")
        ck = cls(path, context, key)
        if restart:
            ck.remove()
        elif ck.exists():
            n = len(ck.load()) if resume else _count_records(ck.path)
            if not resume:
                raise CheckpointError(f"{ck.path} holds {n} completed point(s) of a stopped run: continue it with "
                                      "--resume, or discard them with --restart")
            log.info("resuming from %s: %d completed point(s)", ck.path, n)
        return ck

    def __init__(self, path: str | os.PathLike, context: str, key: Callable[[Any], str] = repr):
        self.path = Path(path)
        self.context = str(context)
        self.key = key
        self._fh = None

    def exists(self) -> bool:
        """True if the file exists (a run was stopped, or has not cleaned up yet)."""
        return self.path.exists()

    def load(self) -> dict[str, PointResult]:
        """The stored points, key -> :class:`PointResult` ({} if there is no file).

        Raises
        ------
        CheckpointError
            The file is not a checkpoint, or was written with another ``context``.
        """
        if not self.path.exists():
            return {}
        done: dict[str, PointResult] = {}
        with open(self.path, "rb") as fh:
            try:
                head = pickle.load(fh)
            except Exception as e:  # noqa: BLE001 - empty, truncated or foreign file
                raise CheckpointError(f"{self.path} is not a readable checkpoint ({_describe(e)}); "
                                      "delete it to start the run afresh") from e
            if not isinstance(head, dict) or head.get("format") != self.FORMAT:
                raise CheckpointError(f"{self.path} is not an xh-dae checkpoint; delete it or choose another output")
            if head.get("context") != self.context:
                raise CheckpointError(f"{self.path} was written by another run ({head.get('context')!r}; this run: "
                                      f"{self.context!r}); its points cannot be reused: start the run afresh")
            for k, res in _records(fh, self.path):
                done[k] = res
        return done

    def add(self, key: str, result: PointResult) -> None:
        """Append one completed point (successful ones only) and sync it to disk."""
        if not result.ok:
            return
        if self._fh is None:
            new = not self.path.exists()
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "ab")
            if new:
                pickle.dump({"format": self.FORMAT, "context": self.context}, self._fh)
        pickle.dump((key, result), self._fh)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Close the file (kept on disk)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def remove(self) -> None:
        """Close and delete the file: call once the run's outputs are written."""
        self.close()
        self.path.unlink(missing_ok=True)


def _records(fh, path):
    """The pickles of a checkpoint file from the current position, up to its end or to a record
    cut short by a kill (logged; that point runs again)."""
    while True:
        try:
            yield pickle.load(fh)
        except EOFError:
            return
        except Exception as e:  # noqa: BLE001 - a record cut short by a kill
            log.warning("%s: ignoring a damaged last record (%s); that point runs again", path, _describe(e))
            return


def _count_records(path) -> int:
    """Records after the header of a checkpoint file, without checking its context."""
    with open(path, "rb") as fh:
        try:
            pickle.load(fh)  # the header
        except Exception:  # noqa: BLE001 - empty or foreign file
            return 0
        return sum(1 for _ in _records(fh, path))


def default_workers() -> int:
    """Number of CPUs this process may use (the default size of a local cluster)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # pragma: no cover - not Linux
        return max(os.cpu_count() or 1, 1)


def call_point(fn: Callable, item) -> PointResult:
    """Call ``fn(item)``, timing it and turning an exception into a failed :class:`PointResult`.

    This is what runs on a worker (and in the serial loop), so both paths record failures and
    times identically.
    """
    t0 = time.perf_counter()
    try:
        value = fn(item)
    except Exception as e:  # noqa: BLE001 - a failed point is data, not a crash of the sweep
        log.debug("point failed:\n%s", traceback.format_exc())
        return PointResult(False, None, _describe(e), time.perf_counter() - t0)
    return PointResult(True, value, None, time.perf_counter() - t0)


def _describe(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0] if msg else ''}".rstrip(": ").strip()


def _dask_log_level() -> int:
    """WARNING for Dask's loggers unless xh-dae logs at DEBUG (``-v``), then INFO."""
    return logging.INFO if logging.getLogger("xh_dae").getEffectiveLevel() <= logging.DEBUG else logging.WARNING


@contextlib.contextmanager
def _dask_logging(level: int):
    names = ["distributed", "distributed.client", "distributed.scheduler", "distributed.worker",
             "distributed.nanny", "distributed.core", "distributed.http.proxy", "tornado"]
    old = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(level)
    try:
        yield
    finally:
        for n, lv in old.items():
            logging.getLogger(n).setLevel(lv)


#: the variables by which Dask's nanny pins its workers' BLAS/OpenMP threads to one
_THREAD_PINS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
#: their values when this module was imported, after NumPy loaded its BLAS: what it runs with
#: (Dask's nanny writes its pins into this process's environment when it starts workers)
_THREADS_AT_IMPORT = {k: os.environ.get(k) for k in _THREAD_PINS}


class PointRunner:
    """Maps point functions over items, serially or on one Dask cluster kept for its lifetime.

    Parameters
    ----------
    workers
        ``None``: a local cluster with :func:`default_workers` processes; ``0`` or ``1``: serial;
        ``N``: a local cluster of N processes. Ignored if ``scheduler`` is given.
    scheduler
        Address of an existing Dask scheduler (``"tcp://host:8786"``), or a
        ``distributed.Client`` or cluster object.
    blas_threads
        ``"pinned"`` (default): a local cluster's workers run BLAS and OpenMP on one thread
        (Dask's pins, right for points that are many and small); ``"inherited"``: the workers
        keep this process's thread settings, so that their linear algebra rounds as this
        process's does (OpenBLAS's SVD of a tall matrix differs in its last bits between one
        and two threads; the workers of one least-squares fit need the same bits as the fit).

    Notes
    -----
    The cluster (or the connection) is started lazily by the first :meth:`map` with more than
    one item, and closed by :meth:`close` (or the ``with`` block). Use as::

        with PointRunner(workers=2) as runner:
            a = runner.map(fn, items)
            b = runner.map(fn, more_items)
    """

    def __init__(self, workers: int | None = None, scheduler=None, blas_threads: str = "pinned"):
        if blas_threads not in ("pinned", "inherited"):
            raise ValueError(f"blas_threads must be 'pinned' or 'inherited', got {blas_threads!r}")
        self.blas_threads = blas_threads
        if workers is not None and int(workers) < 0:
            raise ValueError(f"workers must be >= 0 (0 or 1: serial), got {workers}")
        self.workers = None if workers is None else int(workers)
        self.scheduler = scheduler
        self._client = None
        self._cluster = None
        self._own_client = False

    # ------------------------------------------------------------------ properties
    @property
    def serial(self) -> bool:
        """True if points run in this process (no cluster)."""
        return self.scheduler is None and self.workers is not None and self.workers <= 1

    @property
    def mode(self) -> str:
        """``"serial"``, ``"local-cluster"`` or ``"scheduler"``."""
        if self.scheduler is not None:
            return "scheduler"
        return "serial" if self.serial else "local-cluster"

    @property
    def n_workers(self) -> int:
        """Workers the points are spread over (1 when serial; the live count of a connected cluster)."""
        if self.serial:
            return 1
        if self._client is not None:
            return max(len(self._client.scheduler_info().get("workers", {})), 1)
        return self.workers if self.workers is not None else default_workers()

    def describe(self) -> dict:
        """Where the points run, for summaries: mode, workers, scheduler address."""
        out = {"mode": self.mode, "workers": self.n_workers}
        if self._client is not None:
            out["scheduler"] = self._client.scheduler.address
        elif isinstance(self.scheduler, str):
            out["scheduler"] = self.scheduler
        return out

    # ------------------------------------------------------------------ cluster
    def _connect(self, n_items: int):
        if self._client is not None:
            return self._client
        from distributed import Client  # lazy: dask loads only when a cluster is used

        level = _dask_log_level()
        sched = self.scheduler
        if sched is None:
            from distributed import LocalCluster

            import dask

            n = min(self.workers if self.workers is not None else default_workers(), max(n_items, 1))
            t0 = time.perf_counter()
            # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which also pins glibc's mmap
            # threshold at 128 KiB: every NumPy temporary above it is then mmapped and page-faulted afresh
            # (measured: ~70 000 page faults and 1.9x the CPU time of the same point in this process).
            # Workers get this process's malloc behaviour instead; the thread pins (OMP_NUM_THREADS=1 ...) stay.
            env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
                   if k != "MALLOC_TRIM_THRESHOLD_"}
            if self.blas_threads == "inherited":  # this process's settings, not pins an earlier cluster left
                for k, v in _THREADS_AT_IMPORT.items():
                    env[k] = v  # None: unset (Dask's rule)
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
            # dashboard_address=None leaves the scheduler's HTTP server (health, metrics routes) on its
            # default port 8787, so a second cluster on the machine warns "Port 8787 is already in use";
            # a free local port instead (the dashboard itself stays off).
            with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=level,
                                             scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            self._client = Client(self._cluster)
            self._own_client = True
            log.info("started a local Dask cluster: %d worker processes x 1 thread (%.1f s)", n,
                     time.perf_counter() - t0)
        elif isinstance(sched, str):
            try:
                with _dask_logging(level):
                    self._client = Client(sched, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise ConnectionError(f"could not connect to the Dask scheduler at {sched}: {e}") from e
            self._own_client = True
            log.info("connected to the Dask scheduler at %s (%d workers)", sched, self.n_workers)
        elif hasattr(sched, "submit") and hasattr(sched, "scheduler_info"):  # a Client
            self._client = sched
        else:  # a cluster object
            self._client = Client(sched)
            self._own_client = True
        return self._client

    def close(self) -> None:
        """Close the client and the local cluster this runner started (not ones it was given)."""
        with _dask_logging(_dask_log_level()):
            if self._client is not None and self._own_client:
                self._client.close()
            if self._cluster is not None:
                self._cluster.close()
        self._client = self._cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------------ work
    def on_workers(self, fn: Callable[[], Any]) -> dict:
        """``fn()`` once in every worker process, e.g. to read per-process state.

        Returns
        -------
        dict
            Worker address -> result; ``{"local": fn()}`` when serial. Starts the cluster if it is
            not running yet.
        """
        if self.serial:
            return {"local": fn()}
        client = self._connect(self.n_workers)
        with _dask_logging(_dask_log_level()):
            return dict(client.run(fn))

    def map(self, fn: Callable, items: Iterable, progress: Callable[[int, int], None] | None = None,
            checkpoint: Checkpoint | None = None) -> list[PointResult]:
        """``fn(item)`` for every item; results in the order of ``items``.

        Parameters
        ----------
        fn
            Picklable, deterministic function of one item.
        items
            The inputs (each picklable).
        progress
            ``progress(done, total)`` after each completed point (e.g. a
            :class:`~xh_dae.progress.ProgressBar`), or ``None``. Points taken from the
            checkpoint count as done from the start.
        checkpoint
            A :class:`Checkpoint`: its stored points are not run again, and every point
            completed here is added to it. The caller removes it once its outputs are written.

        Returns
        -------
        list of PointResult
        """
        items = list(items)
        total = len(items)
        out: list[PointResult | None] = [None] * total
        if checkpoint is not None:
            stored = checkpoint.load()
            keys = [checkpoint.key(it) for it in items]
            if len(set(keys)) != len(keys):
                raise ValueError("the checkpoint key is not unique over the items")
            for i, k in enumerate(keys):
                out[i] = stored.get(k)
            if stored:
                log.info("%d of %d point(s) taken from the checkpoint %s", sum(r is not None for r in out), total,
                         checkpoint.path)
        todo = [i for i in range(total) if out[i] is None]
        done0 = total - len(todo)
        if progress is not None:
            progress(done0, total)
        if not todo:
            return out  # type: ignore[return-value]

        def finished(j: int, res: PointResult, done: int) -> None:
            i = todo[j]
            out[i] = res
            if checkpoint is not None:
                checkpoint.add(keys[i], res)
            if progress is not None:
                progress(done0 + done, total)

        try:
            sub = [items[i] for i in todo]
            if self.serial or (len(sub) == 1 and self._client is None and self.scheduler is None):
                for j, item in enumerate(sub):
                    finished(j, call_point(fn, item), j + 1)
            else:
                self._map_dask(fn, sub, finished)
        finally:
            if checkpoint is not None:
                checkpoint.close()
        return out  # type: ignore[return-value]

    def _map_dask(self, fn, items: Sequence, finished: Callable[[int, PointResult, int], None]) -> None:
        from distributed import as_completed  # lazy: dask loads only when a cluster is used

        client = self._connect(len(items))
        with _dask_logging(_dask_log_level()):
            try:
                futures = client.map(call_point, [fn] * len(items), items, pure=False)
            except Exception as e:  # serialisation of fn or an item failed
                raise TypeError(f"could not send the point function to the Dask workers ({_describe(e)}); "
                                "use a module-level function or functools.partial, and picklable items") from e
            where = {f.key: i for i, f in enumerate(futures)}
            done = 0
            try:
                for fut in as_completed(futures):
                    i = where[fut.key]
                    if fut.status == "finished":
                        res = fut.result()
                    else:  # lost worker, cancelled, or an error outside fn (e.g. unpickling)
                        try:
                            exc = fut.exception()
                            err = _describe(exc) if exc is not None else f"task {fut.status}"
                        except Exception as e:  # noqa: BLE001 - cancelled futures raise here
                            err = _describe(e)
                        res = PointResult(False, None, err, float("nan"))
                    fut.release()
                    done += 1
                    finished(i, res, done)
            except BaseException:
                client.cancel(futures)
                raise


def run_points(fn: Callable, items: Iterable, workers: int | None = None, scheduler=None,
               progress: Callable[[int, int], None] | None = None,
               checkpoint: Checkpoint | None = None) -> list[PointResult]:
    """Map ``fn`` over ``items`` serially or on Dask, and return one :class:`PointResult` per item.

    Parameters
    ----------
    fn
        Picklable, deterministic function of one item.
    items
        The inputs.
    workers
        ``None``: a local cluster sized to the machine; ``0``/``1``: serial (no cluster);
        ``N``: a local cluster of N worker processes.
    scheduler
        Address of an existing Dask scheduler, or a ``distributed.Client``/cluster object;
        overrides ``workers``.
    progress
        ``progress(done, total)`` callback, or ``None``.
    checkpoint
        A :class:`Checkpoint` to resume from and add to, or ``None``.

    Returns
    -------
    list of PointResult
        In the order of ``items``; a failed point has ``ok=False`` and its error message.

    Examples
    --------
    >>> from xh_dae.parallel import run_points
    >>> [r.value for r in run_points(abs, [-1, 2, -3], workers=0)]
    [1, 2, 3]
    """
    with PointRunner(workers, scheduler) as runner:
        return runner.map(fn, items, progress, checkpoint)
