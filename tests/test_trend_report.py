"""``xh-report trend``: the weighted trend, its forecast, timestamps and exit codes, on made-up fits.

Where the reference values come from:

* the trend and its forecast: the closed form of a weighted linear fit written out in
  :func:`closed_form` (weighted sums S, S_t, S_y, S_tt, S_ty; slope, intercept and covariance from
  them), the crossing time (L - a)/b and the band-crossing interval as the roots of the quadratic
  (b^2 - q^2 Vbb) tau^2 + 2((a - L) b - q^2 Vab) tau + (a - L)^2 - q^2 Vaa = 0 by ``numpy.roots``,
  with q Student's t quantile from scipy; the code solves the fit by ``numpy.linalg.lstsq`` on
  scaled time instead;
* the robust fit: a point planted 40 standard errors off a line of otherwise exact points must get
  a Huber weight below 0.1 and leave the slope of the other points (a hand-made line) within 1 %;
* timestamps: the made-up files carry the times they are checked against;
* the default parameter set's levels (0.3 mm, 0.5 mm) are the values in ``data/params/default.toml``.

No fit runs: the fits are made-up ``fleet.csv`` rows and ``fit.json`` files in ``tmp_path``.
"""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from xh_dae.analysis.trend import Z95, fit_trend, sigma_from_ci95
from xh_dae.cli.report import main as report_main
from xh_dae.timestamps import file_stamp, format_timestamp, parse_timestamp

DAY = 86400.0
T0 = dt.datetime(2026, 1, 15, 8, tzinfo=dt.timezone.utc).timestamp()


def closed_form(t, y, s, level, sb=0.0):
    """Weighted least squares by the weighted sums (weights 1/(s^2 + sb^2)), and the band crossing
    of ``level``."""
    w = 1 / (s ** 2 + sb ** 2)
    tau = t - t.min()
    S, St, Sy, Stt, Sty = w.sum(), (w * tau).sum(), (w * y).sum(), (w * tau ** 2).sum(), (w * tau * y).sum()
    delta = S * Stt - St ** 2
    b = (S * Sty - St * Sy) / delta
    a = (Stt * Sy - St * Sty) / delta
    r = y - a - b * tau
    phi = max(1.0, (w * r ** 2).sum() / (t.size - 2))
    vaa, vbb, vab = phi * Stt / delta, phi * S / delta, -phi * St / delta
    q = stats.t.ppf(0.975, t.size - 2)
    roots = np.sort(np.roots([b * b - q * q * vbb, 2 * ((a - level) * b - q * q * vab),
                              (a - level) ** 2 - q * q * vaa]).real)
    return dict(a=a, b=b, phi=phi, vaa=vaa, vbb=vbb, vab=vab, t_star=t.min() + (level - a) / b,
                lo=t.min() + roots[0], hi=t.min() + roots[1])


def made_up_points(n=8, scatter=None):
    """Monthly points on 0.1 mm + 0.3 mm/year with alternating residuals of +-0.6 sigma."""
    t = T0 + np.arange(n) * 30.4375 * DAY
    s = np.linspace(2e-6, 4e-6, n)
    y = 1e-4 + 3e-4 * (t - T0) / (365.25 * DAY) + (scatter if scatter is not None else 0.6 * s * (-1) ** np.arange(n))
    return t, y, s


def test_forecast_matches_the_closed_form_of_a_weighted_linear_fit():
    t, y, s = made_up_points()
    level = 5e-4
    ref = closed_form(t, y, s, level)
    for robust in (False, True):
        tr = fit_trend(t, y, s, robust=robust)
        # the residuals are within Huber's 1.345 robust scales: no down-weighting, the closed form holds
        assert np.all(tr.robust_weights == 1.0) and tr.between == 0.0
        assert tr.slope == pytest.approx(ref["b"], rel=1e-9)
        assert tr.intercept == pytest.approx(ref["a"], rel=1e-9)
        assert tr.phi == pytest.approx(ref["phi"], rel=1e-9)
        np.testing.assert_allclose(tr.cov, [[ref["vaa"], ref["vab"]], [ref["vab"], ref["vbb"]]], rtol=1e-8)
        c = tr.crossing(level)
        assert c.bounded
        for got, want in ((c.time, ref["t_star"]), (c.lo, ref["lo"]), (c.hi, ref["hi"])):
            assert abs(got - want) < 60.0  # seconds, of dates ~1 year ahead
        assert c.lo < c.time < c.hi


def test_between_record_scatter_and_variance_factor():
    t, y, s = made_up_points(scatter=0.0 * made_up_points()[2])  # points exactly on the line
    tr = fit_trend(t, y, s, robust=False)
    assert tr.phi == 1.0 and tr.phi_raw < 1e-12 and tr.between == 0.0  # never narrowed below the fits'
    # a 5 um scatter about the line, far beyond the fits' 0.02-0.04 um standard errors (as under model error)
    rng = np.random.default_rng(7)
    t, y, s = made_up_points(n=12, scatter=5e-6 * rng.standard_normal(12))
    s = s / 100
    for robust in (False, True):
        tr = fit_trend(t, y, s, robust=robust)
        assert 2e-6 < tr.between < 1e-5
        ref = closed_form(t, y, s, 5e-4, sb=tr.between)  # the returned s_b is a fixed point:
        if not robust or np.all(tr.robust_weights == 1.0):
            assert tr.slope == pytest.approx(ref["b"], rel=1e-9) and tr.phi == pytest.approx(ref["phi"], rel=1e-9)
        # the standardized residuals' scaled median absolute value is 1 at the returned s_b
        z = (y - tr.value(t)) / np.sqrt(s ** 2 + tr.between ** 2)
        assert 1.482602218505602 * np.median(np.abs(z)) == pytest.approx(1.0, rel=1e-8)


def test_a_planted_outlier_is_down_weighted():
    t, y, s = made_up_points(n=10, scatter=np.zeros(10))
    y = y.copy()
    y[6] += 40 * s[6]
    tr = fit_trend(t, y, s)
    assert tr.robust_weights[6] < 0.1 and tr.outliers[6]
    assert np.sum(tr.outliers) == 1
    assert tr.slope == pytest.approx(3e-4 / (365.25 * DAY), rel=0.01)  # the line of the other nine
    plain = fit_trend(t, y, s, robust=False)
    assert abs(plain.slope / tr.slope - 1) > 0.05  # without robustness the outlier pulls the slope


def test_flat_trend_has_no_bounded_crossing():
    t = T0 + np.arange(6) * 30 * DAY
    s = np.full(6, 2e-6)
    y = 2e-4 + s * np.array([1, -1, 1, -1, 1, -1])
    c = fit_trend(t, y, s).crossing(5e-4)
    assert not c.bounded


def test_timestamp_forms():
    want = T0
    for text in ("2026-01-15T08:00:00Z", "20260115T080000Z", "2026-01-15T08-00-00", "2026-01-15 09:00+01:00"):
        assert parse_timestamp(text) == want, text
    assert file_stamp(T0) == "20260115T080000Z" and format_timestamp(T0) == "2026-01-15T08:00:00Z"
    with pytest.raises(ValueError, match="not an ISO 8601"):
        parse_timestamp("15/01/2026")


# ------------------------------------------------------------------------------ made-up fit folders
def _fleet(folder, values, times=None, statuses=None, names=None, stderr=2e-6, extra=None):
    folder.mkdir(parents=True)
    rows = []
    for i, v in enumerate(values):
        st = statuses[i] if statuses else "ok"
        rec = {"file": names[i] if names else f"rec{i}.csv", "sha256": "0" * 64, "status": st,
               "converged": st == "ok", "identifiable": st == "ok"}
        if times is not None:
            rec["timestamp [UTC]"] = format_timestamp(times[i])
        rec.update({"subsidence [m]": v, "subsidence stderr [m]": stderr,
                    "subsidence ci95 lo [m]": v - Z95 * stderr, "subsidence ci95 hi [m]": v + Z95 * stderr,
                    "subsidence ci method": "sandwich", "reduced chi2 [-]": 1.0, "wall time [s]": 1.0,
                    "fit dir": "", "error": ""})
        rec.update({k: vals[i] for k, vals in (extra or {}).items()})
        rows.append(rec)
    pd.DataFrame(rows).to_csv(folder / "fleet.csv", index=False)
    return folder


def _times(n):
    return [T0 + i * 30.4375 * DAY for i in range(n)]


def _run(argv, capsys):
    rc = report_main([*argv, "--dpi", "40"])  # small figures: the tests check the numbers and files
    return rc, capsys.readouterr()


def test_report_from_fleet_timestamps(tmp_path, capsys):
    vals = [1e-4 + 2.5e-5 * i for i in range(8)]  # up to 0.275 mm: below the alarm level
    fleet = _fleet(tmp_path / "fits", vals, times=_times(8))
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep"), "--json"], capsys)
    assert rc == 0, cap.err
    summary = json.loads(cap.out)
    assert summary["levels_m"] == {"alarm": 3e-4, "danger": 5e-4}  # the default set's levels
    f = {r["level"]: r for r in summary["forecasts"]}
    assert f["alarm"]["status"] == "forecast" and f["danger"]["status"] == "forecast"
    # the points are exactly on a line: the alarm date is where 0.3 mm falls on it
    slope = 2.5e-5 / (30.4375 * DAY)
    assert abs(parse_timestamp(f["alarm"]["crossing"]) - (T0 + (3e-4 - 1e-4) / slope)) < 60
    for name in ("trend.csv", "forecast.csv", "trend.png", "summary.json", "index.html"):
        assert (tmp_path / "rep" / name).is_file()
    table = pd.read_csv(tmp_path / "rep" / "trend.csv")
    assert "subsidence ci95 lo [m]" in table and table["used"].all() and len(table) == 8
    np.testing.assert_allclose(table["subsidence stderr [m]"], 2e-6, rtol=1e-9)
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "data:image/png;base64," in html and "Forecast" in html


def test_danger_exceeded_exits_1(tmp_path, capsys):
    vals = [3e-4, 4e-4, 5e-4, 6e-4]  # the latest fit is above the 0.5 mm danger level
    fleet = _fleet(tmp_path / "fits", vals, times=_times(4))
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep"), "--json"], capsys)
    assert rc == 1
    s = json.loads(cap.out)
    assert s["danger_exceeded"] == ["all records"] and s["exit_code"] == 1
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep2"), "--danger", "7e-4", "--alarm", "6.5e-4"],
                   capsys)
    assert rc == 0, cap.err  # --danger overrides the parameter set's level


def test_timestamps_from_the_file_name_and_group_by(tmp_path, capsys):
    times = _times(6)
    names = [f"data/{m}_{file_stamp(t)}.csv" for t in times for m in ("c1", "c2")]
    vals = [1e-4 + 1e-5 * i for i in range(6) for _ in (0, 1)]
    fleet = _fleet(tmp_path / "fits", vals, names=names)
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep"), "--json", "--timestamp-from", "name",
                    "--group-by", r"name:^(?P<group>c\d)_"], capsys)
    assert rc == 0, cap.err
    s = json.loads(cap.out)
    assert [x["name"] for x in s["series"]] == ["c1", "c2"] and all(x["used"] == 6 for x in s["series"])
    table = pd.read_csv(tmp_path / "rep" / "trend.csv")
    assert sorted(table["timestamp [UTC]"].unique()) == [format_timestamp(t) for t in times]
    # a custom regex with a date only
    names = [f"rec_{dt.datetime.fromtimestamp(t, dt.timezone.utc):%d.%m.%Y}.csv" for t in times]
    fleet = _fleet(tmp_path / "fits2", vals[::2], names=names)
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep2"), "--json", "--timestamp-from",
                    r"name:(?P<d>\d\d)\.(?P<m>\d\d)\.(?P<y>\d{4})"], capsys)
    assert rc == 3 and "not an ISO 8601 timestamp" in cap.err  # group 1 is the day alone: not a date


def test_timestamps_from_the_data_column_and_fit_json(tmp_path, capsys, monkeypatch):
    import hashlib

    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    fits = []
    for i, t in enumerate(_times(4)):
        csv = tmp_path / "data" / f"r{i}.csv"
        csv.write_text(f"time [s],a_y3 [m/s^2],timestamp [UTC]\n0,1.0,{format_timestamp(t, 6)}\n"
                       f"0.0001,1.0,{format_timestamp(t + 1e-4, 6)}\n")
        d = tmp_path / f"fit{i}"
        d.mkdir()
        v = 1e-4 + 2e-5 * i
        (d / "fit.json").write_text(json.dumps({
            "converged": True, "identifiable": True, "data_file": f"data/r{i}.csv",
            "data_sha256": hashlib.sha256(csv.read_bytes()).hexdigest(),
            "estimates": {"subsidence": {"value": v, "ci95": [v - 4e-6, v + 4e-6], "unit": "m"}}}))
        fits.append(str(d / "fit.json"))
    rc, cap = _run(["trend", *fits, "--out", "rep", "--json", "--timestamp-from", "column"], capsys)
    assert rc == 0, cap.err
    table = pd.read_csv(tmp_path / "rep" / "trend.csv")
    assert list(table["timestamp [UTC]"]) == [format_timestamp(t) for t in _times(4)]
    assert sigma_from_ci95(table["subsidence ci95 lo [m]"], table["subsidence ci95 hi [m]"]) == \
        pytest.approx(4e-6 / 1.959963984540054)
    # a changed data file is refused: its hash is not the fit's
    (tmp_path / "data" / "r2.csv").write_text("time [s],a_y3 [m/s^2],timestamp [UTC]\n0,2.0,2026-03-01T00:00Z\n")
    rc, cap = _run(["trend", *fits, "--out", "rep3", "--timestamp-from", "column"], capsys)
    assert rc == 3 and "has changed since it was fitted" in cap.err


@pytest.mark.parametrize("argv, message", [
    (["--timestamp-from", "name:(unclosed"], "does not parse"),
    (["--timestamp-from", "fleet"], "column 'timestamp [UTC]' does not exist"),
    (["--timestamp-from", "name"], "does not match"),
])
def test_bad_input_exits_3(tmp_path, capsys, argv, message):
    fleet = _fleet(tmp_path / "fits", [1e-4, 2e-4, 3e-4])  # no timestamp anywhere, names without dates
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep"), *argv], capsys)
    assert rc == 3 and message in cap.err, cap.err
    assert not (tmp_path / "rep").exists()  # nothing half-written


def test_bad_inputs_exit_3(tmp_path, capsys):
    rc, cap = _run(["trend", str(tmp_path / "nowhere"), "--out", str(tmp_path / "rep")], capsys)
    assert rc == 3 and "does not exist" in cap.err
    (tmp_path / "empty").mkdir()
    rc, cap = _run(["trend", str(tmp_path / "empty"), "--out", str(tmp_path / "rep")], capsys)
    assert rc == 3 and "neither an xh-fit --batch output" in cap.err
    fleet = _fleet(tmp_path / "bad", [1e-4, 2e-4], times=_times(2), statuses=["bad data", "not converged"])
    rc, cap = _run(["trend", str(fleet), "--out", str(tmp_path / "rep")], capsys)
    assert rc == 3 and "status ok" in cap.err
    rc, cap = _run(["trend", str(fleet), "--group-by", "bogus"], capsys)
    assert rc == 2 and "unknown source" in cap.err


def test_levels_are_not_model_inputs():
    """The monitoring levels change neither the compiled DAE's inputs nor its structure (cache key)."""
    from xh_dae.models.compressor_dae import parameter_values, structure_of
    from xh_dae.parameters import load_parameter_set

    p = load_parameter_set("default")
    q = p.updated(subsidence_alarm=1e-4, subsidence_danger=2e-4)
    assert "subsidence_alarm" not in parameter_values(p) and parameter_values(p) == parameter_values(q)
    assert structure_of(p) == structure_of(q)
    from xh_dae.errors import ParameterError

    with pytest.raises(ParameterError, match="must be below subsidence_danger"):
        p.updated(subsidence_alarm=6e-4)


# ------------------------------------------------------------------------------ records with a timestamp
def test_synth_timestamp_names_the_file_and_fills_the_column(tmp_path, capsys):
    from pathlib import Path

    from xh_dae.cli.synth import main as synth_main
    from xh_dae.cli.synth import timestamped_path
    from xh_dae.timestamps import sample_timestamps

    assert timestamped_path(Path("r/c1_{timestamp}.csv"), T0) == Path("r/c1_20260115T080000Z.csv")
    assert timestamped_path(Path("r/accel.csv"), T0) == Path("r/accel_20260115T080000Z.csv")
    stamps = sample_timestamps(T0, [0.0, 1e-4, 0.25])
    assert stamps == ["2026-01-15T08:00:00.000000Z", "2026-01-15T08:00:00.000100Z", "2026-01-15T08:00:00.250000Z"]
    assert synth_main(["--timestamp", "15.01.2026", "--out", str(tmp_path / "a.csv")]) == 2  # before simulating
    assert "ISO 8601" in capsys.readouterr().err
    assert synth_main(["--out", str(tmp_path / "a_{timestamp}.csv")]) == 2
    assert "no --timestamp" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written


def test_the_fit_loader_ignores_the_timestamp_column_and_the_batch_copies_it(tmp_path):
    from xh_dae.estimation.batch import FileItem, _add_timestamps, fleet_table
    from xh_dae.estimation.dataset import load_dataset
    from xh_dae.timestamps import COLUMN, sample_timestamps

    n = 400
    t = np.arange(n) / 10_000.0
    df = pd.DataFrame({"time [s]": t, "a_y3 [m/s^2]": np.sin(2 * np.pi * 50 * t), COLUMN: sample_timestamps(T0, t)})
    path = tmp_path / "rec.csv"
    df.to_csv(path, index=False)
    data = load_dataset(path)  # the fast reader, a string column beside the numbers
    np.testing.assert_allclose(data.channels["a_y3 [m/s^2]"], df["a_y3 [m/s^2]"], rtol=1e-12)
    rows = [{"file": "rec.csv", "sha256": "", "status": "ok", "converged": True, "identifiable": True,
             "estimates": {}, "chi2_reduced": 1.0, "wall_s": 1.0, "folder": "rec", "error": ""},
            {"file": "old.csv", "sha256": "", "status": "bad data", "converged": False, "identifiable": False,
             "estimates": {}, "chi2_reduced": np.nan, "wall_s": 1.0, "folder": "", "error": "x"}]
    summaries = [{"dataset": {}}, None]
    _add_timestamps([FileItem(0, "rec.csv", path.read_bytes(), "", "rec"), FileItem(1, "old.csv", b"t,a\n0,1\n", "", "")],
                    rows, summaries)
    assert summaries[0]["dataset"]["timestamp"] == "2026-01-15T08:00:00.000000Z" and "timestamp" not in rows[1]
    table = fleet_table(rows)
    assert list(table["timestamp [UTC]"]) == ["2026-01-15T08:00:00.000000Z", ""]
    assert "timestamp [UTC]" not in fleet_table(rows[1:])  # fleets without timestamps are as before


def test_forecast_statuses():
    """The status rule of analysis.trend.forecast on a line 0.1 mm + 0.3 mm/year (made-up points)."""
    from xh_dae.analysis.trend import forecast

    t, y, s = made_up_points()
    tr = fit_trend(t, y, s)
    last = t[-1]
    reach_5 = tr.crossing(5e-4).time  # ~1.33 years after T0, ~0.75 years after the last point
    assert forecast(tr, "danger", 5e-4, last, y[-1], 365 * DAY).status == "forecast"
    assert forecast(tr, "danger", 5e-4, last, y[-1], 100 * DAY).status == "not reached within the horizon"
    assert forecast(tr, "alarm", 2e-4, last, y[-1], 365 * DAY).status == "exceeded"  # latest 0.27 mm
    assert forecast(tr, "alarm", 2e-4, last, 1.9e-4, 365 * DAY).status == "reached by the trend"
    assert forecast(None, "alarm", 5e-4, last, y[-1], 365 * DAY).status == "no trend"
    assert last < reach_5 < last + 365 * DAY
