"""``xh-report sensitivity`` and :mod:`xh_dae.analysis.branches`.

The default report runs once into a temporary directory (module fixture). Its page is parsed
with the standard library's ``html.parser``; its numbers are checked against routes that do not
use the report code: jump angles from :func:`xh_dae.jump_angles` at shifted parameter values
(finite differences, root counts), a bounded scalar maximisation of F_n with SciPy (the fold),
and :func:`xh_dae.physics.rodload.rod_load_reversal` point by point.

Reference values and where they come from:

* 4 jumps per revolution near 80.9°, 178.7°, 321.2°, 350.3° at d = 0.1 mm, two of which merge
  and vanish as d grows past ~0.19 mm — issue 2 (the default parameter set's specification);
* the merge at d ≈ 0.18929621844596 mm — ``reports/paper/summary.json`` as first committed
  (``xh-report paper``'s 40-step bisection on the root count, before this module existed;
  ``xh-report paper`` now uses this module's fold Newton, 5e-15 relative away), 0.1893 mm in
  issue 5's brief;
* AD vs central FD relative difference ≤ 1e-5 for the quasi-static model — issue 5.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import math
import struct

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import minimize_scalar

from _html import PageParser
from xh_dae import jump_angles, load_parameter_set
from xh_dae.analysis.branches import (
    analyse_branches,
    branch_letters,
    locate_count_changes,
    newton_fold,
    track_branches,
)
from xh_dae.cli.report import main
from xh_dae.physics.forces import guide_normal_force
from xh_dae.physics.rodload import rod_load_reversal, rod_load_sweep
from xh_dae.analysis.sensitivity import compute_sensitivity
from xh_dae.cli.sensitivity_options import parse_range

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: C/D merge of the default set [m]: reports/paper/summary.json, jump_count_changes[0].subsidence_m
MERGE_PAPER_M = 0.00018929621844596383
#: jump angles at d = 0.1 mm [deg]: issue 2 (rounded to 0.1 deg there)
ISSUE2_ANGLES_DEG = [80.9, 178.7, 321.2, 350.3]
EXPECTED_COLUMNS = ["subsidence [m]", "branch", "direction", "theta [deg]", "dtheta_dk AD [deg/m]",
                    "dtheta_dk FD [deg/m]", "FD step [m]", "rel diff [-]", "F_n at root [N]",
                    "jumps per revolution [-]", "rod-load reversal [deg]", "peak reverse load [%]", "status", "error"]


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:  # argparse usage errors
            code = e.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity")
    code, stdout, _ = _run(["sensitivity", "--out", str(out), "--force", "--json", "-q"])
    assert code == 0
    summary = json.loads(stdout)  # exactly one JSON document on stdout
    page = PageParser()
    page.feed((out / "index.html").read_text(encoding="utf-8"))
    page.close()
    return out, summary, page, pd.read_csv(out / "sensitivity.csv", keep_default_na=False, na_values=[""])


@pytest.fixture(scope="module")
def default_params():
    return load_parameter_set("default")


# ---------------------------------------------------------------------------- the page
def test_every_image_and_table_the_page_references_is_present(report):
    out, summary, page, _ = report
    on_disk = {p.name: p.read_bytes() for p in out.glob("*.png")}
    assert set(on_disk) == {f["file"] for f in summary["figures"]}
    assert len(page.imgs) == len(summary["figures"]) == 4
    for img in page.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == PNG_SIGNATURE and png[12:16] == b"IHDR"
        width, height = struct.unpack(">II", png[16:24])
        assert 300 < width < 2000 and 200 < height < 2000
        assert png in on_disk.values()  # the page embeds exactly the PNG files written beside it
        assert img.get("alt")
    for f in summary["figures"]:
        assert f["id"] in page.ids
    for tid in summary["tables"]:
        assert tid in page.tables, tid
        assert len(page.tables[tid]) >= 2 and all(page.tables[tid][1:]), tid  # header + data rows
    for href in page.links:  # table of contents and file links all resolve
        if href.startswith("#"):
            assert href[1:] in page.ids, href
        else:
            assert (out / href).is_file(), href
    assert {"sensitivity.csv", "summary.json", "params.toml"} <= set(page.links)
    assert page.external == []  # self-contained: nothing fetched from elsewhere
    assert sum((out / f).stat().st_size for f in summary["files"]) < 3e6


def test_numbers_table_is_the_csv(report):
    _, _, page, df = report
    rows = page.tables["numbers"]
    header, body = rows[0], rows[1:]
    assert len(body) == len(df)
    got = pd.DataFrame(body, columns=header)
    assert list(got["branch"]) == list(df["branch"])
    np.testing.assert_allclose(got["theta [deg]"].astype(float), df["theta [deg]"], atol=5.1e-9)
    np.testing.assert_allclose(got["dtheta_dk AD [deg/m]"].astype(float), df["dtheta_dk AD [deg/m]"], rtol=1e-9)


# ---------------------------------------------------------------------------- the CSV
def test_csv_has_one_row_per_point_and_branch_with_units(report, default_params):
    _, summary, _, df = report
    assert list(df.columns) == EXPECTED_COLUMNS
    vals = np.linspace(0.0, 5e-4, 101)  # the documented default sweep
    np.testing.assert_array_equal(np.unique(df["subsidence [m]"]), vals)
    counts = jump_angles(default_params, vals).counts  # independent of the report code
    assert len(df) == counts.sum()
    assert (df.groupby("subsidence [m]").size().to_numpy() == counts).all()
    assert set(df["status"]) == {"ok"} and df["error"].isna().all()
    assert sorted(set(df["branch"])) == ["A", "B", "C", "D"]


def test_ad_and_fd_agree_to_1e_5_in_the_csv(report):
    _, summary, _, df = report
    ad, fd = df["dtheta_dk AD [deg/m]"].to_numpy(), df["dtheta_dk FD [deg/m]"].to_numpy()
    rel = np.abs(ad - fd) / np.maximum(np.abs(ad), np.abs(fd))
    np.testing.assert_allclose(df["rel diff [-]"], rel, rtol=1e-6, atol=1e-14)  # deg rounding
    assert rel.max() <= 1e-5
    assert summary["ad_vs_fd"]["met"] and summary["ad_vs_fd"]["max"] == pytest.approx(rel.max(), rel=1e-6)
    print(f"AD vs FD: max relative difference {rel.max():.3e} over {rel.size} jumps")


def test_ad_column_matches_an_independent_central_difference(report, default_params):
    """The AD column against FD of :func:`jump_angles` roots (xtol 1e-14) with a fixed step 2e-9 m."""
    _, _, _, df = report
    h = 2e-9
    sel = df[(df["subsidence [m]"] > 0) & ((df["subsidence [m]"] < 1.7e-4) | (df["subsidence [m]"] > 2.1e-4))]
    sel = sel.iloc[::7]
    d = sel["subsidence [m]"].to_numpy()
    jp = jump_angles(default_params, d + h, xtol=1e-14, with_sensitivity=False)
    jm = jump_angles(default_params, d - h, xtol=1e-14, with_sensitivity=False)
    for i, (theta, ad) in enumerate(zip(sel["theta [deg]"], sel["dtheta_dk AD [deg/m]"])):
        t = math.radians(theta)
        tp = jp.angles(i)[np.argmin(np.abs(np.angle(np.exp(1j * (jp.angles(i) - t)))))]
        tm = jm.angles(i)[np.argmin(np.abs(np.angle(np.exp(1j * (jm.angles(i) - t)))))]
        fd = math.degrees(float(np.angle(np.exp(1j * (tp - tm)))) / (2 * h))
        assert fd == pytest.approx(ad, rel=1e-5)


def test_rod_load_columns_match_the_physics_module(report, default_params):
    _, _, _, df = report
    per_point = df.drop_duplicates("subsidence [m]")
    for _, row in per_point.iloc[::20].iterrows():
        r = rod_load_reversal(default_params.updated(subsidence=float(row["subsidence [m]"])))
        assert row["rod-load reversal [deg]"] == pytest.approx(r.reversal_deg, rel=1e-12)
        assert row["peak reverse load [%]"] == pytest.approx(r.peak_reverse_percent, rel=1e-12)


def test_vectorised_rod_load_equals_the_physics_module_for_speed(default_params):
    speeds = np.array([250.0, 496.0, 740.0])
    rl = rod_load_sweep(default_params, "speed_rpm", speeds)
    for i, s in enumerate(speeds):
        r = rod_load_reversal(default_params.updated(speed_rpm=s)).to_dict()
        for f in ("compression_deg", "tension_deg", "reversal_deg", "peak_reverse_percent", "meets_api618"):
            assert rl[f][i] == pytest.approx(r[f], rel=1e-12), f


def test_rod_load_reversal_is_the_one_value_case_of_the_sweep(default_params):
    """physics.rodload: rod_load_reversal == rod_load_sweep at one value, to the last bit; the sampled variant
    (the DAE's) agrees on a fine grid."""
    from xh_dae.physics.forces import quasi_static_forces
    from xh_dae.physics.rodload import ROD_LOAD_FIELDS, rod_load_reversal_sampled

    for d in (0.0, 1e-4, 3e-4):
        p = default_params.updated(subsidence=d)
        one = rod_load_reversal(p).to_dict()
        sw = rod_load_sweep(default_params, "subsidence", [d], angles=True)
        for f in ROD_LOAD_FIELDS:
            assert one[f] == sw[f][0], f
        assert one["reversal_angles_deg"] == sw["reversal_angles_deg"][0].tolist()
        theta = np.linspace(0.0, 2 * math.pi, 3601)
        smp = rod_load_reversal_sampled(theta, quasi_static_forces(theta, p).F_x).to_dict()
        assert smp["reversal_deg"] == pytest.approx(one["reversal_deg"], abs=1e-6)
        assert smp["peak_reverse_percent"] == pytest.approx(one["peak_reverse_percent"], rel=1e-12)


# ---------------------------------------------------------------------------- births and deaths
def test_cd_merge_is_located_to_1e_9_and_checked_independently(report, default_params):
    _, summary, page, _ = report
    (ev,) = summary["events"]
    assert ev["kind"] == "death" and ev["branches"] == ["C", "D"]
    assert (ev["count_below"], ev["count_above"]) == (4, 2)
    v = ev["value"]
    assert v == pytest.approx(MERGE_PAPER_M, rel=1e-9)
    assert ev["bracket"][0] <= v <= ev["bracket"][1] and ev["bracket_rel_width"] <= 1e-9
    # 1) the root count just below and just above differs
    below, above = v * (1 - 1e-9), v * (1 + 1e-9)
    assert jump_angles(default_params, [below, above], with_sensitivity=False).counts.tolist() == [4, 2]
    # 2) without any root finding: the local maximum of F_n between C and D touches zero there
    def fn_max(d):
        p = {**default_params.to_dict(), "subsidence": d}
        r = minimize_scalar(lambda t: -guide_normal_force(t, p), bounds=(math.radians(325), math.radians(345)),
                            method="bounded", options={"xatol": 1e-12})
        return -r.fun, math.degrees(r.x)
    (f_lo, t_lo), (f_hi, _) = fn_max(below), fn_max(above)
    assert f_lo > 0 > f_hi
    assert t_lo == pytest.approx(ev["angle_deg"], abs=1e-3)
    # the table on the page shows the same value
    rows = page.tables["events"]
    cell = dict(zip(rows[0], rows[1]))["subsidence [m]"]
    assert float(cell) == pytest.approx(v, rel=1e-14)
    print(f"C/D merge at d = {v:.15g} m; counts at ±1e-9 relative: 4 / 2; max F_n there {f_lo:.2e} / {f_hi:.2e} N")


def test_fold_newton_satisfies_the_fold_condition(default_params):
    theta, k, conv, res = newton_fold(default_params, "subsidence", [math.radians(334.0)], [1.9e-4])
    assert conv[0] and res[0] < 1e-12
    p = {**default_params.to_dict(), "subsidence": float(k[0])}
    h = 1e-6
    f0 = guide_normal_force(theta[0], p)
    df = (guide_normal_force(theta[0] + h, p) - guide_normal_force(theta[0] - h, p)) / (2 * h)
    scale = abs(guide_normal_force(theta[0], {**p, "subsidence": 0.0}))  # |F_n| without the rod force
    assert abs(f0) < 1e-9 * scale and abs(df) < 1e-6 * scale
    assert k[0] == pytest.approx(MERGE_PAPER_M, rel=1e-9)


def test_branches_carry_the_paper_letters(report):
    _, summary, _, df = report
    br = {b["branch"]: b for b in summary["branches"]}
    assert [br[x]["direction"] for x in "ABCD"] == ["down", "up", "down", "up"]
    assert br["A"]["to"] == br["B"]["to"] == 5e-4 and br["C"]["to"] == br["D"]["to"] < 1.9e-4
    at = df[np.isclose(df["subsidence [m]"], 1e-4, rtol=1e-12)]
    assert list(at["branch"]) == ["A", "B", "C", "D"]
    np.testing.assert_allclose(at["theta [deg]"], ISSUE2_ANGLES_DEG, atol=0.05)


def test_tracking_names_at_the_first_point_and_letters_new_branches(default_params):
    """Speed sweep 250-700 rpm: 2 jumps at the low end, a pair born in between (new letters C, D)."""
    vals = np.linspace(250.0, 700.0, 46)
    a = analyse_branches(default_params, vals, "speed_rpm", ref=0)
    assert [b.letter for b in a.branches] == ["A", "B", "C", "D"]
    assert [b.first for b in a.branches[:2]] == [0, 0] and a.branches[2].first == a.branches[3].first > 0
    (ev,) = a.events
    assert ev.kind == "birth" and ev.branches == ("C", "D") and ev.method == "fold Newton"
    assert vals[a.branches[2].first - 1] < ev.value < vals[a.branches[2].first]
    c = jump_angles(default_params, [ev.value * (1 - 1e-9), ev.value * (1 + 1e-9)], "speed_rpm").counts
    assert c.tolist() == [2, 4]
    assert branch_letters(3, used=["A", "C"]) == ["B", "D", "E"]
    assert branch_letters(28)[-2:] == ["AA", "AB"]


def test_tracking_follows_a_branch_across_360_degrees(default_params):
    """Branch D starts at 0° for d = 0 and continues at 359.9° for d > 0: one branch, unwrapped."""
    vals = np.linspace(0.0, 1e-4, 11)
    j = jump_angles(default_params, vals)
    brs = track_branches(j, ref=10)
    d = brs[3]
    assert d.letter == "D" and d.k.tolist() == list(range(11))
    assert np.degrees(d.theta[0]) == pytest.approx(360.0, abs=1e-9)
    assert np.all(np.abs(np.diff(np.degrees(d.theta))) < 2.0)


def test_two_changes_inside_one_interval_are_both_found():
    """Multisection on a synthetic count 4 -> 2 -> 4 inside one sweep interval."""
    def count(x):
        x = np.asarray(x)
        return np.where((x > 0.31) & (x < 0.62), 2, 4)
    b = locate_count_changes(count, [0.0, 1.0], [4, 4], rtol=1e-12, extra=[0])
    assert [(x.c_lo, x.c_hi) for x in b] == [(4, 2), (2, 4)]
    assert b[0].lo <= 0.31 <= b[0].hi and b[1].lo <= 0.62 <= b[1].hi
    assert all(x.hi - x.lo <= 1e-12 for x in b)


# ---------------------------------------------------------------------------- other sweeps and options
def test_speed_sweep_has_a_default_range_and_a_2d_map(tmp_path, default_params):
    out = tmp_path / "speed"
    code, stdout, _ = _run(["sensitivity", "--param", "speed_rpm", "--param2", "discharge_pressure",
                            "--range2", "2e5:4e5:5", "--branch", "C", "--out", str(out), "--json", "-q"])
    assert code == 0
    s = json.loads(stdout)
    nominal = default_params["speed_rpm"]
    assert (s["range"]["lo"], s["range"]["hi"], s["range"]["n"]) == (0.5 * nominal, 1.5 * nominal, 101)
    m = pd.read_csv(out / "map2d.csv")
    assert list(m.columns) == ["speed_rpm [rpm]", "discharge_pressure [Pa]", "jumps per revolution [-]",
                               "theta C [deg]", "status", "error"]
    assert len(m) == 101 * 5
    # every count in the map equals the root count of the model at that grid point
    for w in (2e5, 4e5):
        row = m[m["discharge_pressure [Pa]"] == w]
        c = jump_angles(default_params.updated(discharge_pressure=w), row["speed_rpm [rpm]"].to_numpy(),
                        "speed_rpm", with_sensitivity=False).counts
        assert (row["jumps per revolution [-]"].to_numpy() == c).all()
    assert {"fig_map_jumps.png", "fig_map_branch_C.png"} <= {f["file"] for f in s["figures"]}
    assert s["ad_vs_fd"]["max"] <= 1e-5


@pytest.mark.parametrize("argv, message", [
    (["--guide", "bilateral"], "options of the DAE model"),
    (["--model", "dae", "--rod-modes", "13"], "out of range"),
    (["--model", "dae", "--cycles", "1"], "at least 2 revolutions"),
    (["--model", "dae", "--guide", "rigid"], "invalid choice"),
    (["--param", "double_acting"], "cannot be swept"),
    (["--param", "no_such_parameter"], "unknown parameter"),
    (["--range", "5e-4:0:11"], "LO < HI"),
    (["--range", "0:5e-4:x"], "N must be an integer"),
    (["--param", "polytropic_exponent", "--range", "0.9:1.3:5"], "invalid parameter set"),
    (["--param", "gravity"], "give --range"),
    (["--workers", "-1"], "must be >= 0"),
    (["--range2", "1:2:3"], "needs --param2"),
    (["--param2", "subsidence"], "same as --param"),
    (["--branch", "Q"], "needs --param2"),
    (["--model", "bogus"], "invalid choice"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, argv, message):
    out = tmp_path / "never"
    code, stdout, stderr = _run(["sensitivity", *argv, "--out", str(out)])
    assert code == 2
    assert message in stderr
    assert stdout == "" and not out.exists()


def test_locked_sweep_value_is_named_in_the_message(tmp_path):
    # subsidence must stay below conrod_length - crank_radius = 0.48 m (default set, issue 2)
    code, _, stderr = _run(["sensitivity", "--range", "0:0.6:4", "--out", str(tmp_path / "x")])
    assert code == 2 and "subsidence = 0.6 m" in stderr and "locked mechanism" in stderr


def test_parse_range():
    r = parse_range("0:5e-4:101")
    assert (r.lo, r.hi, r.n) == (0.0, 5e-4, 101) and r.values[-1] == 5e-4
    assert parse_range("1:2").n == 101


def test_branch_not_in_map_is_a_usage_error(default_params):
    from xh_dae.errors import UsageError

    with pytest.raises(UsageError, match="no branch 'Z'"):
        compute_sensitivity(default_params, values=np.linspace(0, 5e-4, 6), param2="speed_rpm",
                            values2=np.linspace(400, 600, 3), branch="Z")


@pytest.mark.parametrize("kwargs, error, python, cli", [
    ({"param": "double_acting"}, "UsageError", "param='double_acting'", "--param double_acting"),
    ({"values": [0.0, 0.6]}, "ParameterError", "values: 1 of 2 sweep values", "--range: 1 of 2 sweep values"),
    ({"param2": "subsidence", "values2": [0.0, 1e-4]}, "UsageError", "param2='subsidence' is the same as param",
     "--param2 subsidence is the same as --param"),
    ({"model": "dae", "model_options": {"rod_modes": 13}}, "UsageError", "rod_modes=13 is out of range",
     "--rod-modes 13 is out of range"),
])
def test_library_errors_name_the_arguments_as_the_caller_wrote_them(default_params, kwargs, error, python, cli):
    """From Python the messages name the keywords; with the command line's names, its options."""
    from xh_dae.cli.sensitivity_options import CLI_NAMES
    from xh_dae.errors import XhError

    kwargs = {"values": [0.0, 1e-4], **kwargs}
    for names, expected in ((None, python), (CLI_NAMES, cli)):
        with pytest.raises(XhError) as e:
            compute_sensitivity(default_params, **kwargs, **({} if names is None else {"names": names}))
        assert type(e.value).__name__ == error and e.value.message.startswith(expected), e.value.message
        if names is None:
            assert "--" not in e.value.message + (e.value.hint or "")
