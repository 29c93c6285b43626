"""``xh-report paper``: the page is self-contained, complete, and its numbers are the model's.

The CLI runs once into a temporary directory (module fixture); the page is parsed with the
standard library's ``html.parser`` and compared against the model evaluated here through the
public API, independently of the report code.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import struct

import numpy as np
import pytest

from _html import PageParser
from xh_dae import QuasiStaticModel, load_parameter_set
from xh_dae.cli.report import main
from xh_dae.parameters import SPECS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXPECTED_FIGURES = ["Fig 2(a)", "Fig 2(b)", "Fig 2(c)", "Fig 4", "Fig 5", "Fig 6", "Fig 7", "Fig 8(a)",
                    "Fig 8(b)", "Fig 9"]
DEFAULT_SERIES_MM = (0.05, 0.10, 0.15)


def _run(argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def _exit_code(argv) -> int:
    """main()'s return value, or the code of the SystemExit argparse raises on a usage error."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def _parse(path) -> PageParser:
    p = PageParser()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _table(page: PageParser, tid: str) -> list[dict]:
    rows = page.tables[tid]
    header = rows[0]
    return [dict(zip(header, r)) for r in rows[1:]]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code, stdout = _run(["paper", "--out", str(out), "--force", "--json", "-q"])
    assert code == 0
    summary = json.loads(stdout)  # exactly one JSON document on stdout
    return out, summary, _parse(out / "index.html")


def test_every_image_is_an_embedded_decodable_png(report):
    out, summary, page = report
    assert len(page.imgs) == len(EXPECTED_FIGURES)
    files = {f["file"] for f in summary["figures"]}
    on_disk = {p.read_bytes() for p in out.glob("*.png")}
    assert {p.name for p in out.glob("*.png")} == files
    for img in page.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == PNG_SIGNATURE
        assert png[12:16] == b"IHDR"
        width, height = struct.unpack(">II", png[16:24])
        assert 300 < width < 2000 and 200 < height < 2000
        assert png in on_disk  # the page shows exactly the PNG files written next to it
        assert img.get("alt")
    # self-contained: no scripts, style sheets or frames fetched from elsewhere
    assert page.external == []


def test_every_figure_is_present_with_an_honest_caption(report):
    _, summary, page = report
    captions = [f["caption"].strip() for f in page.figures]
    assert len(captions) == len(EXPECTED_FIGURES)
    for label, cap, fig in zip(EXPECTED_FIGURES, captions, page.figures):
        assert cap.startswith(label + ".")
        number = label.split()[1].split("(")[0]
        assert f"Reconstruction of the paper's Fig {number}" in cap
        assert fig["img"] is not None and len(cap) > 80
    assert [f["label"] for f in summary["figures"]] == EXPECTED_FIGURES


def test_parameter_table_lists_every_parameter_with_value_and_unit(report):
    _, _, page = report
    p = load_parameter_set("default")
    rows = {r["name"]: r for r in _table(page, "parameters")}
    assert set(rows) == set(SPECS)
    for name, s in SPECS.items():
        row = rows[name]
        assert row["description"] == s.description
        assert row["unit"] == (s.unit or "–")
        v = p[name]
        if isinstance(v, bool):
            assert row["value"] == ("true" if v else "false")
        elif isinstance(v, str):
            assert row["value"] == v
        elif v is None:  # an optional parameter not given (pressure_card)
            assert row["value"] == "–"
        else:
            assert float(row["value"]) == pytest.approx(v, rel=1e-6)


def test_jump_table_equals_the_model_jump_angles(report):
    _, summary, page = report
    rows = _table(page, "jump-angles")
    model = QuasiStaticModel(load_parameter_set("default"))
    d_si = np.array(DEFAULT_SERIES_MM) * 1e-3
    j = model.jump_angles(d_si)
    assert sorted({float(r["d [mm]"]) for r in rows}) == list(DEFAULT_SERIES_MM)
    for k, d_mm in enumerate(DEFAULT_SERIES_MM):
        mine = [r for r in rows if float(r["d [mm]"]) == d_mm]
        assert len(mine) == j.counts[k] == 4
        np.testing.assert_allclose([float(r["angle [deg]"]) for r in mine], j.angles_deg(k), atol=5.01e-4)
        np.testing.assert_allclose([float(r["dθ/dd [deg/mm]"]) for r in mine],
                                   np.degrees(j.sensitivity(k)) * 1e-3, atol=5.01e-4)
        assert [r["direction"] for r in mine] == ["up" if s > 0 else "down" for s in j.directions(k)]
        assert [r["jump"] for r in mine] == ["A", "B", "C", "D"]
        # the unit of the sensitivity column really is deg per mm: central difference in d
        h = 1e-7
        jp, jm = model.jump_angles([d_si[k] + h]), model.jump_angles([d_si[k] - h])
        fd = (jp.angles_deg(0) - jm.angles_deg(0)) / (2 * h * 1e3)
        np.testing.assert_allclose([float(r["dθ/dd [deg/mm]"]) for r in mine], fd, rtol=2e-3, atol=2e-3)
    # summary.json carries the same numbers at full precision
    for k, s in enumerate(summary["series"]):
        np.testing.assert_allclose([x["angle_deg"] for x in s["jumps"]], j.angles_deg(k), atol=1e-8)


def test_figure_7_caption_and_summary_name_the_default_jumps(report):
    _, summary, page = report
    base = summary["base"]
    assert base["subsidence_m"] == pytest.approx(1e-4)
    assert [x["letter"] for x in base["jumps"]] == ["A", "B", "C", "D"]
    np.testing.assert_allclose([x["angle_deg"] for x in base["jumps"]], [80.913, 178.714, 321.175, 350.282],
                               atol=1e-3)
    cap7 = page.figures[EXPECTED_FIGURES.index("Fig 7")]["caption"]
    for x in base["jumps"]:
        assert f"{x['letter']} = {x['angle_deg']:.1f}°" in cap7
    # Fig 8(b): the jumps C and D merge somewhere in 0..0.5 mm, found by bisection on the count
    (change,) = summary["jump_count_changes"]
    assert (change["count_below"], change["count_above"]) == (4, 2)
    model = QuasiStaticModel(load_parameter_set("default"))
    d = change["subsidence_m"]
    assert model.jump_angles([d - 1e-8]).counts[0] == 4 and model.jump_angles([d + 1e-8]).counts[0] == 2


def test_custom_series_and_summary_line(tmp_path):
    out = tmp_path / "custom"
    code, stdout = _run(["paper", "--out", str(out), "--series", "2e-4", "--sweep-max", "3e-4", "--dpi", "40",
                         "-q"])
    assert code == 0
    line = stdout.strip()
    assert "\n" not in line
    assert line.startswith("paper: 10 figures; d = 0.1 mm: 4 jumps per revolution at A 80.91, B 178.71, "
                           "C 321.17, D 350.28 deg")
    assert line.endswith(str(out / "index.html"))
    page = _parse(out / "index.html")
    rows = _table(page, "jump-angles")
    # the series d = 0.2 mm (past the merge of C and D: two jumps) plus the set's own d = 0.1 mm
    j = QuasiStaticModel(load_parameter_set("default")).jump_angles([2e-4, 1e-4])
    for k, d_mm in enumerate((0.2, 0.1)):
        mine = [float(r["angle [deg]"]) for r in rows if float(r["d [mm]"]) == d_mm]
        np.testing.assert_allclose(mine, j.angles_deg(k), atol=5.01e-4)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sweep"]["subsidence_max_m"] == pytest.approx(3e-4)
    assert summary["dpi"] == 40


@pytest.mark.parametrize("argv", [
    ["paper", "--series", "abc"],
    ["paper", "--series", "1e-4,1"],            # 1 m: locked mechanism
    ["paper", "--dpi", "0"],
    ["paper", "--sweep-max", "-1e-4"],
    ["paper", "--set", "subsidence=oops"],
    ["paper", "--set", "no_such_parameter=1"],
    ["paper", "--params", "no_such_set"],
    ["paper", "--bogus"],
    ["bogus"],
    [],
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, argv, capsys):
    out = tmp_path / "never"
    args = argv + (["--out", str(out)] if argv[:1] == ["paper"] else [])
    assert _exit_code(args) == 2
    assert not out.exists()
    assert "error" in capsys.readouterr().err


def test_non_empty_out_dir_needs_force(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("x")
    assert _exit_code(["paper", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_html_builder_escapes_text_and_tables_dataframes(tmp_path):
    import pandas as pd

    from xh_dae.plotting.style import new_figure
    from xh_dae.reports.html import HtmlReport

    rep = HtmlReport("T <1>")
    rep.heading("A & B")
    rep.heading("A & B")  # same text: a distinct id
    rep.paragraph("x < y")
    rep.table(pd.DataFrame({"n": [1, 2], "x [m]": [0.5, float("nan")]}), id="t", formats={"x [m]": "{:.2f}"})
    fig, axes = new_figure()
    axes[0, 0].plot([0, 1], [0, 1])
    blk = rep.figure(fig, "A line. More text.", label="Fig X")
    path = rep.write(tmp_path / "r.html", footer="")
    page = _parse(path)
    text = path.read_text()
    assert "<h1>T &lt;1&gt;</h1>" in text and "<p>x &lt; y</p>" in text
    assert '<h2 id="a-b">A &amp; B</h2>' in text and 'id="a-b-2"' in text
    assert page.tables["t"] == [["n", "x [m]"], ["1", "0.50"], ["2", "–"]]
    (fig_parsed,) = page.figures
    assert fig_parsed["caption"] == "Fig X. A line. More text."
    assert fig_parsed["img"]["alt"] == "A line"
    assert base64.b64decode(fig_parsed["img"]["src"].split(",", 1)[1]) == blk.png
    assert not list(tmp_path.glob("*.part"))
