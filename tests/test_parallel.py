"""The parallel point runner (:mod:`xh_dae.parallel`) and the per-point sweep path on Dask.

One ``LocalCluster`` with 2 worker processes (1 thread each) is started for the module. The
reference for every cluster result is the same computation run serially in this process
(``workers=0``), and for the per-point sweep also the vectorised quasi-static sweep; the
agreement asked for is 1e-12 relative (issue 5: "the same results as a serial run (to 1e-12)").
"""

from __future__ import annotations

import math
import sys

import cloudpickle
import numpy as np
import pytest

from xh_dae import load_parameter_set
from xh_dae.parallel import (Checkpoint, CheckpointError, PointResult, PointRunner, call_point, default_workers,
                              run_points)
from xh_dae.analysis.sensitivity import compute_sensitivity
from xh_dae.analysis.sensitivity.quasi_static_point import quasi_static_point
from xh_dae.reports.sensitivity import sensitivity_table

# worker processes cannot import this test module: ship its functions by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

ITEMS = [4.0, 9.0, -1.0, "x", 2.0]


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def _check_items(res):
    """The results of math.sqrt over ITEMS: -1 and "x" fail, the rest are their square roots."""
    assert [r.ok for r in res] == [True, True, False, False, True]
    assert [r.value for r in res] == [2.0, 3.0, None, None, math.sqrt(2.0)]
    assert res[2].error == "ValueError: math domain error"
    assert res[3].error.startswith("TypeError:")
    assert all(r.error is None for r in res if r.ok)
    assert all(math.isfinite(r.seconds) for r in res)  # failed points record their time too


def test_serial_run_keeps_order_and_records_failures():
    calls = []
    res = run_points(math.sqrt, ITEMS, workers=0, progress=lambda d, t: calls.append((d, t)))
    _check_items(res)
    assert calls[0] == (0, 5) and calls[-1] == (5, 5) and len(calls) == 6


def test_serial_fallback_starts_no_cluster():
    for w in (0, 1):
        with PointRunner(workers=w) as r:
            assert r.serial and r.mode == "serial"
            assert [x.value for x in r.map(abs, [-1, -2])] == [1, 2]
            assert r._client is None and r._cluster is None
    # a single item never starts a cluster either, even with the machine-sized default
    with PointRunner() as r:
        assert r.map(abs, [-3])[0].value == 3
        assert r._client is None
    assert default_workers() >= 1


def test_bad_worker_count_is_rejected():
    with pytest.raises(ValueError, match="workers must be >= 0"):
        PointRunner(workers=-2)


def test_call_point_turns_exceptions_into_failed_results():
    r = call_point(int, "not a number")
    assert isinstance(r, PointResult) and not r.ok and r.value is None
    assert r.error.startswith("ValueError: invalid literal")


def test_cluster_gives_the_serial_results_and_completes_around_failures(client):
    calls = []
    res = run_points(math.sqrt, ITEMS, scheduler=client, progress=lambda d, t: calls.append((d, t)))
    _check_items(res)
    assert calls[-1] == (5, 5)
    serial = run_points(math.sqrt, ITEMS, workers=0)
    assert [(r.ok, r.value, r.error) for r in res] == [(r.ok, r.value, r.error) for r in serial]
    # the runner really used the cluster's two workers
    with PointRunner(scheduler=client) as r:
        assert r.mode == "scheduler"
        r.map(abs, [1, 2])
        assert r.n_workers == 2
    assert client.status == "running"  # a given client is not closed by the runner


def _failing_point(params, bad: float):
    """Quasi-static point that raises at subsidence == bad (a deliberately failing sweep point)."""
    if params["subsidence"] == bad:
        raise RuntimeError(f"deliberate failure at d = {bad:g}")
    return quasi_static_point(params, "subsidence", fd_scale=5e-4)


def _table_numbers(df):
    cols = [c for c in df.columns if df[c].dtype.kind == "f"]
    return df[cols].to_numpy(dtype=float)


def test_per_point_sweep_on_cluster_equals_serial_and_vectorised(client):
    p = load_parameter_set("default")
    vals = np.linspace(0.0, 5e-4, 21)
    with PointRunner(scheduler=client) as runner:
        par = compute_sensitivity(p, values=vals, per_point=True, runner=runner)
    ser = compute_sensitivity(p, values=vals, per_point=True, workers=0)
    vec = compute_sensitivity(p, values=vals)
    assert par.how == ser.how == "per point" and vec.how == "vectorised"
    assert par.runner["mode"] == "scheduler" and ser.runner["mode"] == "serial"
    for other in (ser, vec):
        np.testing.assert_allclose(par.jumps.theta, other.jumps.theta, rtol=1e-12, atol=0)
        np.testing.assert_allclose(par.jumps.dtheta_dk, other.jumps.dtheta_dk, rtol=1e-12, atol=0)
        np.testing.assert_allclose(par.fd, other.fd, rtol=1e-12, atol=0)
        np.testing.assert_allclose([e.value for e in par.events], [e.value for e in other.events], rtol=1e-12)
        a, b = sensitivity_table(par), sensitivity_table(other)
        assert list(a["branch"]) == list(b["branch"]) and list(a["status"]) == list(b["status"])
        np.testing.assert_allclose(_table_numbers(a), _table_numbers(b), rtol=1e-12, atol=1e-300)
    assert [e.branches for e in par.events] == [("C", "D")]


def test_failed_sweep_point_is_recorded_while_the_rest_completes(client):
    import functools

    p = load_parameter_set("default")
    vals = np.linspace(0.0, 5e-4, 11)
    bad = float(vals[3])
    with PointRunner(scheduler=client) as runner:
        d = compute_sensitivity(p, values=vals, point=functools.partial(_failing_point, bad=bad), runner=runner)
    assert d.ok.tolist() == [i != 3 for i in range(vals.size)]
    df = sensitivity_table(d)
    failed = df[df["status"] == "failed"]
    assert len(failed) == 1
    assert failed["subsidence [m]"].iloc[0] == bad
    assert failed["error"].iloc[0] == f"RuntimeError: deliberate failure at d = {bad:g}"
    ok = df[df["status"] == "ok"]
    # every other point has its jumps (4 below the C/D merge at ~0.189 mm, 2 above: issue 2)
    expected = sum(4 if v < 1.89e-4 else 2 for i, v in enumerate(vals) if i != 3)
    assert len(ok) == expected
    # the branches continue across the failed point: still A-D and one death of C/D
    assert [b.letter for b in d.branches] == ["A", "B", "C", "D"]
    assert [(e.kind, e.branches) for e in d.events] == [("death", ("C", "D"))]


def test_progress_bar_logs_each_step_when_not_on_a_terminal(caplog):
    """Off a terminal the bar is silent on its stream but, given a logger, logs each completed
    step once (a repeated call with the same count adds no line), with the count and time left."""
    import io
    import logging

    from xh_dae.progress import ProgressBar

    stream = io.StringIO()
    logger = logging.getLogger("test_progress")
    with caplog.at_level(logging.INFO, logger="test_progress"):
        with ProgressBar("study", 3, stream=stream, logger=logger) as bar:
            res = run_points(math.sqrt, [1.0, 4.0, 9.0], workers=0, progress=bar)
            bar(3, 3)
    assert [r.value for r in res] == [1.0, 2.0, 3.0]
    assert stream.getvalue() == ""
    lines = [r.getMessage() for r in caplog.records if r.name == "test_progress"]
    assert [line.split(":")[1].split(",")[0].strip() for line in lines] == ["1/3 done", "2/3 done", "3/3 done"]
    assert "about 0.0 min left" in lines[-1]


# ---------------------------------------------------------------------------------------------- checkpoints
CALLS: list = []


def _counted_sqrt(x):
    CALLS.append(x)
    return math.sqrt(x)


def test_checkpoint_resumes_a_stopped_run_and_retries_failed_points(tmp_path):
    path = tmp_path / "run.ckpt"
    CALLS.clear()
    first = run_points(_counted_sqrt, ITEMS, workers=0, checkpoint=Checkpoint(path, "method A"))
    _check_items(first)
    assert CALLS == ITEMS
    # a second run with the same context: the three successful points come from the file, the two
    # failed ones run again; the results are the same objects' values in the same order
    CALLS.clear()
    calls = []
    again = run_points(_counted_sqrt, ITEMS, workers=0, checkpoint=Checkpoint(path, "method A"),
                       progress=lambda d, t: calls.append((d, t)))
    _check_items(again)
    assert CALLS == [-1.0, "x"]
    assert calls[0] == (3, 5) and calls[-1] == (5, 5)
    assert [r.seconds for r in again if r.ok] == [r.seconds for r in first if r.ok]  # stored, not rerun
    # the items in another order: matched by key, not position
    CALLS.clear()
    shuffled = run_points(_counted_sqrt, [2.0, 9.0, 4.0], workers=0, checkpoint=Checkpoint(path, "method A"))
    assert [r.value for r in shuffled] == [math.sqrt(2.0), 3.0, 2.0] and CALLS == []


def test_checkpoint_of_another_context_or_file_is_refused(tmp_path):
    path = tmp_path / "run.ckpt"
    run_points(math.sqrt, [1.0, 4.0], workers=0, checkpoint=Checkpoint(path, "commit abc"))
    with pytest.raises(CheckpointError, match="another run"):
        run_points(math.sqrt, [1.0, 4.0], workers=0, checkpoint=Checkpoint(path, "commit def"))
    foreign = tmp_path / "notes.txt"
    foreign.write_text("not a checkpoint\n")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        Checkpoint(foreign, "commit abc").load()


def test_checkpoint_ignores_a_record_cut_short_by_a_kill(tmp_path, caplog):
    path = tmp_path / "run.ckpt"
    ck = Checkpoint(path, "c")
    run_points(math.sqrt, [1.0, 4.0, 9.0], workers=0, checkpoint=ck)
    assert sorted(ck.load()) == ["1.0", "4.0", "9.0"]
    data = path.read_bytes()
    path.write_bytes(data[:-5])  # the last record half-written
    with caplog.at_level("WARNING", logger="xh_dae.parallel"):
        assert sorted(Checkpoint(path, "c").load()) == ["1.0", "4.0"]
    assert "damaged last record" in caplog.text
    ck.remove()
    assert not path.exists()


def test_cluster_run_takes_stored_points_from_the_checkpoint(client, tmp_path):
    path = tmp_path / "run.ckpt"
    ck = Checkpoint(path, "c")
    # a stored point with a value the function would not give: it must come back unchanged
    ck.add(repr(4.0), PointResult(True, "stored", None, 0.0))
    ck.close()
    res = run_points(math.sqrt, ITEMS, scheduler=client, checkpoint=Checkpoint(path, "c"))
    assert [r.value for r in res] == ["stored", 3.0, None, None, math.sqrt(2.0)]
    assert sorted(Checkpoint(path, "c").load()) == [repr(2.0), repr(4.0), repr(9.0)]  # the new successes added


def test_checkpoint_start_never_discards_a_stopped_run_silently(tmp_path):
    path = tmp_path / "run.ckpt"
    run_points(math.sqrt, [1.0, 4.0], workers=0, checkpoint=Checkpoint.start(path, "c"))
    with pytest.raises(CheckpointError, match="holds 2 completed point.*--resume.*--restart"):
        Checkpoint.start(path, "c")
    with pytest.raises(CheckpointError, match="exclude each other"):
        Checkpoint.start(path, "c", resume=True, restart=True)
    assert len(Checkpoint.start(path, "c", resume=True).load()) == 2
    with pytest.raises(CheckpointError, match="another run"):
        Checkpoint.start(path, "d", resume=True)
    assert Checkpoint.start(path, "d", restart=True).load() == {} and not path.exists()


def test_local_cluster_takes_a_free_port_when_8787_is_taken():
    # a second cluster on the machine (another user's, another run) holds 8787: ours must start
    # without Dask's "Port 8787 is already in use" warning, bound to the local interface only
    import socket
    import warnings

    pytest.importorskip("distributed")
    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:
        pass  # something on this machine holds it already: the same situation
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)
            with PointRunner(workers=2) as r:
                assert [x.value for x in r.map(abs, [-1, -2])] == [1, 2]
                addr = r._cluster.scheduler.http_server  # noqa: SLF001 - where the HTTP routes listen
                ports = [s.getsockname() for s in addr._sockets.values()]
        assert ports and all(host == "127.0.0.1" and port != 8787 for host, port in ports)
    finally:
        holder.close()
