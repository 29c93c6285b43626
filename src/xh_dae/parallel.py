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

Logging
-------
Dask's own loggers (``distributed.*``) are set to WARNING while the runner works, unless the
``xh_dae`` logger is at DEBUG (``-v`` on the command line), in which case they log at INFO.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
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

    Notes
    -----
    The cluster (or the connection) is started lazily by the first :meth:`map` with more than
    one item, and closed by :meth:`close` (or the ``with`` block). Use as::

        with PointRunner(workers=2) as runner:
            a = runner.map(fn, items)
            b = runner.map(fn, more_items)
    """

    def __init__(self, workers: int | None = None, scheduler=None):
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
            with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=level)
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

    def map(self, fn: Callable, items: Iterable, progress: Callable[[int, int], None] | None = None
            ) -> list[PointResult]:
        """``fn(item)`` for every item; results in the order of ``items``.

        Parameters
        ----------
        fn
            Picklable, deterministic function of one item.
        items
            The inputs (each picklable).
        progress
            ``progress(done, total)`` after each completed point (e.g. a
            :class:`~xh_dae.progress.ProgressBar`), or ``None``.

        Returns
        -------
        list of PointResult
        """
        items = list(items)
        total = len(items)
        if progress is not None:
            progress(0, total)
        if total == 0:
            return []
        if self.serial or (total == 1 and self._client is None and self.scheduler is None):
            out = []
            for i, item in enumerate(items):
                out.append(call_point(fn, item))
                if progress is not None:
                    progress(i + 1, total)
            return out
        return self._map_dask(fn, items, progress)

    def _map_dask(self, fn, items: Sequence, progress) -> list[PointResult]:
        from distributed import as_completed  # lazy: dask loads only when a cluster is used

        client = self._connect(len(items))
        out: list[PointResult | None] = [None] * len(items)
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
                        out[i] = fut.result()
                    else:  # lost worker, cancelled, or an error outside fn (e.g. unpickling)
                        try:
                            exc = fut.exception()
                            err = _describe(exc) if exc is not None else f"task {fut.status}"
                        except Exception as e:  # noqa: BLE001 - cancelled futures raise here
                            err = _describe(e)
                        out[i] = PointResult(False, None, err, float("nan"))
                    fut.release()
                    done += 1
                    if progress is not None:
                        progress(done, len(items))
            except BaseException:
                client.cancel(futures)
                raise
        return out  # type: ignore[return-value]


def run_points(fn: Callable, items: Iterable, workers: int | None = None, scheduler=None,
               progress: Callable[[int, int], None] | None = None) -> list[PointResult]:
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
        return runner.map(fn, items, progress)
