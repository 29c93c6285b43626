"""``xh-report sensitivity --model dae``: the DAE point model (:mod:`xh_dae.analysis.sensitivity.dae_point`).

References and where they come from:

* AD vs central FD relative difference ≤ 1e-3 for the DAE away from switching points — issue 5;
* the bilateral DAE with the static rod law (``rod_modes=0``) *is* the quasi-static model of the
  paper to round-off (:mod:`xh_dae.models.compressor_dae` docstring), so its jump angles and dθ/dk
  must agree with the quasi-static ones of :func:`xh_dae.jump_angles` (IFT by CasADi, roots to
  1e-14 rad) — an independent route for the AD, including the ω-dependence of a speed sweep;
* the C/D merge of the default set near d ≈ 0.1893 mm — issue 5's brief / ``reports/paper``;
* serial and 2-worker results identical to 1e-12 — issue 5 ("the same results as a serial run").

The DAE's compiled code goes to a temporary cache directory for this module; it is compiled once
by the serial run in this process, and the module's 2-worker ``LocalCluster`` (started after the
cache directory is set) must load it from there without compiling.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import io
import json
import math
import sys
from html.parser import HTMLParser

import cloudpickle
import numpy as np
import pandas as pd
import pytest

from xh_dae import jump_angles, load_parameter_set
from xh_dae.cli.report import main
from xh_dae.errors import SolverError, UsageError
from xh_dae.parallel import PointRunner
from xh_dae.analysis.sensitivity import compute_sensitivity, point_function
from xh_dae.analysis.sensitivity import dae_events, dae_point, dae_run
from xh_dae.reports.sensitivity import sensitivity_table

# worker processes cannot import this test module: ship its functions by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

#: a cheap DAE for most tests: the paper's bilateral guide with a 2-function rod, 180 points per rev
BILATERAL = {"guide": "bilateral", "rod_modes": 2, "points_per_rev": 180}
TARGET = 1e-3
#: C/D merge of the quasi-static model [m]: reports/paper/summary.json (fold Newton)
MERGE_QS_M = 0.00018929621844596285


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """A fresh compile cache for this module (and no DAE built in this process before it)."""
    from xh_dae.models import compressor_dae

    d = tmp_path_factory.mktemp("xh-cache-dae")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XH_DAE_CACHE_DIR", str(d))
        for cached in (compressor_dae._built, dae_run._sensitivity_dae, dae_run.output_rate_function):
            cached.cache_clear()  # objects built earlier hold code loaded from another cache
        yield d
        for cached in (compressor_dae._built, dae_run._sensitivity_dae, dae_run.output_rate_function):
            cached.cache_clear()


@pytest.fixture(scope="module")
def client(cache_dir):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def params():
    return load_parameter_set("default")


@pytest.fixture(scope="module")
def sweep(cache_dir, params):
    """A 6-point bilateral subsidence sweep 0..0.5 mm, serially in this process (compiles the DAE)."""
    return compute_sensitivity(params, "subsidence", np.linspace(0.0, 5e-4, 6), model="dae", workers=0,
                               model_options=BILATERAL)


def _process_compile_stats():
    from xh_dae.solvers import compile as c

    return dict(c.STATS)


# ---------------------------------------------------------------------------- AD vs FD
def test_ad_matches_fd_away_from_switches(sweep):
    d = sweep
    assert d.model == "dae" and d.how == "per point" and d.ok.all()
    assert [b.letter for b in d.branches] == ["A", "B", "C", "D"]
    mx = d.max_rel_diff()
    assert mx["n_compared"] >= 10 and mx["max"] <= TARGET
    ok = ~d.near_switch
    assert np.all(d.rel[ok] <= TARGET)
    # the jumps flagged are those of the two points around the C/D merge, nothing else
    flagged = sorted({float(d.values[k]) for k in d.jumps.index[d.near_switch]})
    assert flagged == [1e-4, 2e-4]
    assert all("event sequence changes" in r for r, n in zip(d.switch_reason, d.near_switch) if n)
    (ev,) = d.events
    assert ev.kind == "death" and ev.branches == ("C", "D") and ev.value == pytest.approx(1.893e-4, rel=1e-3)
    assert ev.rel_width <= 2e-9
    print(f"DAE AD vs FD: max relative difference {mx['max']:.2e} over {mx['n_compared']} jumps "
          f"({mx['n_near_switch']} near a switch excluded); C/D death at d = {ev.value:.12g} m")


def test_static_rod_death_is_the_quasi_static_merge(cache_dir, params):
    """Bilateral, rod_modes = 0 (the quasi-static model): the C/D death located on DAE runs is the QS merge."""
    d = compute_sensitivity(params, "subsidence", np.linspace(1.5e-4, 2.25e-4, 4), model="dae", workers=0,
                            model_options={**BILATERAL, "rod_modes": 0, "points_per_rev": 360})
    (ev,) = d.events
    assert ev.kind == "death" and ev.branches == ("C", "D") and ev.method == "bisection"
    assert ev.value == pytest.approx(MERGE_QS_M, rel=1e-7) and ev.rel_width <= 5e-9


def test_table_marks_near_switch_rows(sweep):
    df = sensitivity_table(sweep)
    assert set(df["status"]) == {"ok", "near switch"}
    near = df[df["status"] == "near switch"]
    assert len(near) == int(sweep.near_switch.sum()) and near["error"].str.len().min() > 20


def test_static_rod_bilateral_dae_is_the_quasi_static_model(params):
    """rod_modes = 0, bilateral: θ_j and dθ_j/dk (subsidence, and speed with its ω-dependence) as the paper's model."""
    for param, value, scale, ad_rtol in (("subsidence", 1e-4, 5e-4, 1e-5), ("speed_rpm", 400.0, 744.0, 2e-4)):
        p = params.updated({param: value})
        r = dae_point.dae_point(p, param, scale, guide="bilateral", rod_modes=0, points_per_rev=360)
        q = jump_angles(p, [value], param, xtol=1e-14)
        o = np.argsort(np.mod(q.theta, 2 * math.pi))
        np.testing.assert_allclose(r["theta"], np.mod(q.theta[o], 2 * math.pi), atol=1e-7)
        np.testing.assert_allclose(r["dtheta_dk"], q.dtheta_dk[o], rtol=ad_rtol)
        rel = np.abs(r["dtheta_dk"] - r["dtheta_dk_fd"]) / np.abs(r["dtheta_dk"])
        assert rel.max() <= TARGET and not r["near_switch"].any()


def test_jumps_that_do_not_depend_on_k_are_compared_against_the_fd_resolution(cache_dir, params):
    """Jumps A, B lie in the suction phase and do not depend on the discharge pressure: AD ≈ 0 (1e-23), the FD is
    noise ε/(2h); the relative difference is taken against the FD's resolution over the target, not 0."""
    d = compute_sensitivity(params, "discharge_pressure", [2.9e5, 3.1e5], model="dae", workers=0,
                            model_options={**BILATERAL, "rod_modes": 0})
    h = d.fd_step
    np.testing.assert_allclose(d.rel_floor, dae_point.ANGLE_NOISE_RAD / (2 * h) / TARGET)
    independent = np.abs(d.jumps.dtheta_dk) < 1e-15
    assert independent.sum() == 4 and np.all(np.abs(d.fd[independent]) < TARGET * d.rel_floor[independent])
    assert np.all(d.rel[~d.near_switch] <= TARGET)


# ---------------------------------------------------------------------------- parallel
def test_two_workers_give_the_serial_results_and_load_the_compiled_code(sweep, client, params, cache_dir):
    vals = sweep.values[[0, 2, 3, 5]]
    fn = point_function("dae", "subsidence", 5e-4, **BILATERAL)
    items = [params.updated(subsidence=float(v)) for v in vals]
    calls = []
    with PointRunner(scheduler=client) as runner:
        par = runner.map(fn, items, progress=lambda done, total: calls.append((done, total)))
        stats = runner.on_workers(_process_compile_stats)
    ser = PointRunner(workers=0).map(fn, items)
    assert calls[-1] == (4, 4)
    for a, b in zip(ser, par):
        assert a.ok and b.ok
        for key in ("theta", "dtheta_dk", "dtheta_dk_fd", "fd_step"):
            np.testing.assert_allclose(b.value[key], a.value[key], rtol=1e-12, atol=0)
        assert b.value["rod_load"] == a.value["rod_load"]
        assert b.value["info"]["compiled"] and b.value["info"]["libraries_compiled"] == 0
    # both workers found the libraries the serial sweep compiled into this module's cache
    assert len(stats) == 2
    assert all(s["compiled"] == 0 and s["reused"] >= 2 for s in stats.values()), stats
    assert len(list(cache_dir.glob("compressor_bilateral_n2*.so"))) >= 2


def _dae_point_with_step_budget(params, bad: float, **kw):
    """The DAE point, with an IDAS step budget far too small at subsidence == bad (a real solver failure)."""
    extra = {"max_num_steps": 20} if params["subsidence"] == bad else {}
    return dae_point.dae_point(params, **kw, **extra)


def test_failed_dae_point_is_recorded_while_the_rest_completes(client, params):
    vals = np.linspace(0.0, 5e-4, 5)
    bad = float(vals[1])
    kw = {"param": "subsidence", "fd_scale": 5e-4, "guide": "bilateral", "rod_modes": 0, "points_per_rev": 180}
    point = functools.partial(_dae_point_with_step_budget, bad=bad, **kw)
    count = functools.partial(_dae_point_with_step_budget, bad=bad, **{**kw, "fd": False})
    with PointRunner(scheduler=client) as runner:
        d = compute_sensitivity(params, values=vals, model="dae", point=point, count_point=count, runner=runner)
    assert d.ok.tolist() == [True, False, True, True, True]
    df = sensitivity_table(d)
    failed = df[df["status"] == "failed"]
    assert len(failed) == 1 and failed["subsidence [m]"].iloc[0] == bad
    assert failed["error"].iloc[0].startswith("SolverError:") and "IDA_TOO_MUCH_WORK" in failed["error"].iloc[0]
    assert (df["status"] != "failed").sum() == 4 + 2 + 2 + 2  # 4 jumps below the C/D merge, 2 above
    assert [b.letter for b in d.branches] == ["A", "B", "C", "D"]  # tracked across the failed point


# ---------------------------------------------------------------------------- contact guide
def test_contact_guide_liftoff_ad_matches_fd(cache_dir, params):
    if not dae_run.contact_law_is_sensitivity_safe(params["contact_exponent"]):
        with pytest.raises(SolverError, match="contact-guide sensitivities are unavailable"):
            dae_point.dae_point(params, "subsidence", 5e-4, guide="contact", rod_modes=0, points_per_rev=180)
        pytest.skip("contact-guide sensitivities need a contact law whose second derivative is finite out of "
                    "contact (xh_dae.physics.contact.contact_force: fmax(δ, 0)^n gives 0·∞ = NaN)")
    r = dae_point.dae_point(params, "subsidence", 5e-4, guide="contact", rod_modes=0, points_per_rev=180)
    assert r["theta"].size == 4 and r["info"]["impacts_per_revolution"] >= 4
    rel = np.abs(r["dtheta_dk"] - r["dtheta_dk_fd"]) / np.abs(r["dtheta_dk"])
    assert np.all(rel[~r["near_switch"]] <= TARGET)


def test_contact_guide_counts_liftoffs_without_sensitivities(cache_dir, params):
    r = dae_point.dae_point(params, "subsidence", 5e-4, fd=False, guide="contact", rod_modes=0, points_per_rev=180)
    # lift-offs lie a little before the quasi-static jump angles (80.9, 178.7, 321.2, 350.3 deg: issue 2)
    assert r["direction"].tolist() == [-1, 1, -1, 1]
    assert np.all(np.abs(np.degrees(r["theta"]) - [80.9, 178.7, 321.2, 350.3]) < 12.0)
    assert r["switch_signature"].count("+") >= 4


# ---------------------------------------------------------------------------- command line
class _Page(HTMLParser):
    """Images and table ids of a page."""

    def __init__(self):
        super().__init__()
        self.imgs, self.tables, self.external = [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        elif tag == "table":
            self.tables.append(a.get("id"))
        elif tag in ("script", "link", "iframe"):
            self.external.append(tag)


def test_cli_writes_a_dae_report(cache_dir, tmp_path):
    out = tmp_path / "dae"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["sensitivity", "--model", "dae", "--guide", "bilateral", "--rod-modes", "0", "--points-per-rev",
                     "90", "--range", "0:5e-4:4", "--workers", "0", "--out", str(out), "--json", "-q"])
    assert code == 0
    summary = json.loads(buf.getvalue())
    assert summary["model"] == "dae" and summary["dae"]["options"]["guide"] == "bilateral"
    assert summary["ad_vs_fd"]["met"] and summary["ad_vs_fd"]["target"] == TARGET
    page = _Page()
    page.feed((out / "index.html").read_text(encoding="utf-8"))
    assert len(page.imgs) == len(summary["figures"]) == 4 and page.external == []
    for src in page.imgs:
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(summary["tables"]) <= set(page.tables)
    df = pd.read_csv(out / "sensitivity.csv", keep_default_na=False, na_values=[""])
    assert set(df["status"]) <= {"ok", "near switch"} and len(df) == 4 + 4 + 2 + 2


# ---------------------------------------------------------------------------- options
@pytest.mark.parametrize("options, message", [
    ({"guide": "rigid"}, "unknown guide"),
    ({"cycles": 1}, "at least 2 revolutions"),
    ({"rod_modes": 13}, "out of range"),
    ({"points_per_rev": 8}, "too small"),
])
def test_bad_dae_options_are_usage_errors(params, options, message):
    with pytest.raises(UsageError, match=message):
        compute_sensitivity(params, values=[0.0, 1e-4], model="dae", workers=0, model_options=options)


def test_event_signature_ignores_where_the_revolution_starts():
    assert dae_events.event_signature(["U-", "L+", "L-", "U+"]) == dae_events.event_signature(["L+", "L-", "U+", "U-"])
    assert dae_events.event_signature([]) == ""
