"""Model adequacy of a fit (:mod:`xh_dae.estimation.adequacy`) and its figure.

Reference values and where they come from (none is produced by the module under test):

* white Gaussian noise of standard deviation σ, n samples: the DFT coefficients of the
  interior bins are independent, each bin's power σ²/n·χ²₂ (exponential), so the power of a
  band of m of the M interior bins over the total is Beta(m, M − m) distributed: mean m/M,
  standard deviation √(p(1 − p)/(M + 1)) with p = m/M; m/M equals the band's width over the
  Nyquist frequency to 1/M (bin counting). The tolerance is 5 standard deviations plus 2/M.
  A segment's mean square of n_k samples is σ²·χ²_{n_k}/n_k, so its RMS/σ has standard
  deviation ≈ 1/√(2 n_k); tolerance 5 of those;
* a sine of amplitude A on an exact DFT bin over a whole number of periods: all its power in
  that one bin, mean square A²/2 exactly (Σ sin² over whole periods = n/2 when 2f/f_s is not
  an integer); off-bin (300.37 Hz, 1 s): the rectangular window's leakage at Δ bins from the
  tone is at most 1/(4Δ²) of its power (sin x ≥ 2x/π), so beyond the band edges (≥ 199 bins
  away) at most 2·Σ_{j≥199} 1/(4j²) ≤ 1/(2·198) ≈ 0.25 % per exponential, < 1 % in all;
* a burst: on a 0.5° grid (3 revolutions, samples at 0.25°, 0.75°, …) every 10° segment has
  20 samples per revolution, 60 in all; a residual B on the 8 samples per revolution in
  92–96° gives segment 9 (90–100°) the RMS B·√(24/60) and the whole record B·√(24/2160);
* angles: θ mod 360° by hand (−90° → 270°, 360° + 95° → 95°, −350° → 10°).
"""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from xh_dae.estimation.adequacy import (
    DEFAULT_BANDS,
    band_shares,
    clip_bands,
    model_adequacy,
    periodogram,
    segment_index,
)
from xh_dae.plotting.adequacy import plot_residuals

CH = "a_y3 [m/s^2]"
FS = 20000.0


def _record(n=20000, fs=FS, rpm=1000.0, phase=0.0):
    t = np.arange(n) / fs
    return t, phase + 2 * np.pi * rpm / 60.0 * t


def _adequacy(t, ang, residual, sigma=1.0, chi2=1.0, chi2_max=1.1, **kw):
    residual = np.asarray(residual, dtype=float)
    measured = {CH: np.zeros_like(residual)}
    fitted = {CH: residual}
    return model_adequacy(t, ang, measured, fitted, {CH: sigma}, chi2, chi2_max, **kw)


@pytest.fixture(scope="module")
def white():
    rng = np.random.default_rng(20240917)
    t, ang = _record()
    sigma = 0.5
    r = rng.normal(0.0, sigma, t.size)
    return t, ang, r, sigma, _adequacy(t, ang, r, sigma=sigma)


def test_white_noise_band_shares_are_bandwidth_fractions(white):
    t, _, _, _, a = white
    n = t.size
    M = n // 2  # interior bins 1 … n/2 − 1 plus the Nyquist bin
    bands = a["channels"][CH]["bands"]
    assert [(b["lo_hz"], b["hi_hz"]) for b in bands] == [(0, 100), (100, 500), (500, 2000), (2000, 10000)]
    for b in bands:
        p = b["white_share"]
        assert p == pytest.approx((b["hi_hz"] - b["lo_hz"]) / 10000.0)
        tol = 5 * math.sqrt(p * (1 - p) / (M + 1)) + 2.0 / M
        assert abs(b["power_share"] - p) < tol, b
        assert b["excess"] == pytest.approx(b["power_share"] / p)
    assert sum(b["power_share"] for b in bands) == pytest.approx(1.0, abs=1e-12)
    assert "like white noise" in a["messages"][1]
    assert "no crank-angle segment reaches 1.5 σ" in a["messages"][1]


def test_white_noise_segment_rms_is_sigma(white):
    t, _, r, sigma, a = white
    ch = a["channels"][CH]
    segs = ch["segments"]
    assert len(segs) == 36
    assert [s["start_deg"] for s in segs] == pytest.approx([10.0 * k for k in range(36)])
    assert [s["end_deg"] for s in segs] == pytest.approx([10.0 * k + 10 for k in range(36)])
    assert sum(s["n"] for s in segs) == t.size
    for s in segs:
        assert abs(s["rms_over_sigma"] - 1.0) < 5 / math.sqrt(2 * s["n"]), s
        assert s["rms_m_s2"] == pytest.approx(s["rms_over_sigma"] * sigma)
    assert abs(ch["rms_over_sigma"] - 1.0) < 5 / math.sqrt(2 * t.size)
    assert ch["rms_m_s2"] == pytest.approx(math.sqrt(np.mean(r ** 2)))
    assert len(ch["worst_segments"]) == 3
    worst = sorted((s["rms_over_sigma"] for s in segs), reverse=True)[:3]
    assert [w["rms_over_sigma"] for w in ch["worst_segments"]] == worst


def test_periodogram_parseval():
    # Σ P_k = mean((r − r̄)²), for odd and even n
    rng = np.random.default_rng(1)
    for n in (1001, 1000):
        r = rng.normal(3.0, 2.0, n)
        f, p = periodogram(r, 5000.0)
        assert f[-1] <= 2500.0 and f[1] == pytest.approx(5000.0 / n)
        assert p.sum() == pytest.approx(np.var(r), rel=1e-12)
        assert p[0] == pytest.approx(0.0, abs=1e-20)


def test_sine_on_a_bin_all_power_in_its_band():
    A = 2.0
    t, ang = _record()
    r = A * np.sin(2 * np.pi * 300.0 * t)
    a = _adequacy(t, ang, r, sigma=0.1)
    ch = a["channels"][CH]
    shares = {(b["lo_hz"], b["hi_hz"]): b["power_share"] for b in ch["bands"]}
    assert shares[(100, 500)] == pytest.approx(1.0, abs=1e-12)
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-12)
    assert ch["rms_m_s2"] == pytest.approx(A / math.sqrt(2), rel=1e-12)
    assert ch["rms_over_sigma"] == pytest.approx(A / math.sqrt(2) / 0.1, rel=1e-12)
    # excess = 1 / (400 Hz / 10 kHz)
    assert ch["bands"][1]["excess"] == pytest.approx(25.0, rel=1e-9)
    assert "100 % of the residual power lies in 100–500 Hz (white noise: 4 %)" in a["messages"][1]


def test_sine_off_bin_leakage_bounded():
    t, ang = _record()
    a = _adequacy(t, ang, 2.0 * np.sin(2 * np.pi * 300.37 * t + 0.3))
    share = a["channels"][CH]["bands"][1]["power_share"]
    assert share > 0.99


def _burst():
    deg = 0.25 + 0.5 * np.arange(3 * 720)
    t = np.arange(deg.size) * 1e-4
    ang = np.radians(deg)
    B = 3.0
    r = np.where((np.mod(deg, 360) > 92) & (np.mod(deg, 360) < 96), B, 0.0)
    assert np.count_nonzero(r) == 24
    return t, ang, r, B


def test_burst_segment_is_the_worst():
    t, ang, r, B = _burst()
    sigma = 0.5
    a = _adequacy(t, ang, r, sigma=sigma, chi2=40.0)
    ch = a["channels"][CH]
    assert [s["n"] for s in ch["segments"]] == [60] * 36
    worst = ch["worst_segments"][0]
    assert (worst["start_deg"], worst["end_deg"]) == (90.0, 100.0)
    assert worst["rms_m_s2"] == pytest.approx(B * math.sqrt(24 / 60), rel=1e-12)
    assert worst["rms_over_sigma"] == pytest.approx(B * math.sqrt(24 / 60) / sigma, rel=1e-12)
    for k, s in enumerate(ch["segments"]):
        if k != 9:
            assert s["rms_m_s2"] == 0.0
    assert ch["rms_m_s2"] == pytest.approx(B * math.sqrt(24 / 2160), rel=1e-12)
    msg = a["messages"][1]
    assert msg.startswith(CH + ": ")
    assert "the largest misfit is at 90–100° (RMS 3.79 σ)" in msg   # 3·√0.4/0.5 = 3.795


def test_segment_counts_sum_to_n_for_any_segment_count():
    t, ang = _record(n=4999, phase=-7.0)
    r = np.ones(t.size)
    for segs in (1, 7, 36, 72):
        a = _adequacy(t, ang, r, segments=segs)
        s = a["channels"][CH]["segments"]
        assert len(s) == segs and sum(x["n"] for x in s) == t.size
        assert a["segment_width_deg"] == pytest.approx(360.0 / segs)


def test_angles_wrap():
    # θ mod 360° by hand
    deg = np.array([-90.0, 360.0 + 95.0, -350.0, 10.0, 725.0, -0.0, 359.99, -1e-13])
    expect = [27, 9, 1, 1, 0, 0, 35, 0]   # 270°, 95°, 10°, 10°, 5°, 0°, 359.99°, 0° (a hair below 360°)
    assert segment_index(np.radians(deg), 36).tolist() == expect
    # shifting every angle by whole revolutions changes nothing
    t, ang = _record(n=3000)
    r = np.random.default_rng(5).normal(size=t.size)
    base = _adequacy(t, ang, r)
    for m in (-4, -1, 3, 50):
        other = _adequacy(t, ang + 2 * np.pi * m, r)
        assert [s["n"] for s in other["channels"][CH]["segments"]] == \
               [s["n"] for s in base["channels"][CH]["segments"]]
        assert [s["rms_m_s2"] for s in other["channels"][CH]["segments"]] == \
               pytest.approx([s["rms_m_s2"] for s in base["channels"][CH]["segments"]], rel=1e-12)


def test_chi2_flags_and_summary():
    t, ang = _record(n=2000)
    r = np.random.default_rng(2).normal(size=t.size)
    ok = _adequacy(t, ang, r, chi2=0.98, chi2_max=1.1)
    assert ok["adequate"] is True and ok["chi2_reduced"] == 0.98 and ok["chi2_max"] == 1.1
    assert ok["summary_line"].startswith("the model explains the data")
    assert _adequacy(t, ang, r, chi2=1.1, chi2_max=1.1)["adequate"] is True   # ≤, not <
    bad = _adequacy(t, ang, r, chi2=82.0, chi2_max=1.1)
    assert bad["adequate"] is False
    assert bad["summary_line"] == ("the model does not explain the data to the noise level: reduced chi^2 82 "
                                   "> 1.1; the estimates and intervals account for this model error "
                                   "(see model_adequacy in fit.json)")
    assert bad["messages"][0].startswith("model error: ")
    assert _adequacy(t, ang, r, chi2=math.nan, chi2_max=1.1)["adequate"] is False
    nolimit = _adequacy(t, ang, r, chi2=5.0, chi2_max=math.inf)
    assert nolimit["adequate"] is True and nolimit["chi2_max"] is None


def test_bands_clipped_to_nyquist():
    # f_s = 2 kHz: 500–2000 becomes 500–1000, 2000–inf is dropped; white shares tile [0, f_N]
    t, ang = _record(n=4000, fs=2000.0)
    r = np.random.default_rng(3).normal(size=t.size)
    a = _adequacy(t, ang, r)
    bands = a["channels"][CH]["bands"]
    assert a["nyquist_hz"] == pytest.approx(1000.0)
    assert [(b["lo_hz"], b["hi_hz"]) for b in bands] == [(0, 100), (100, 500), (500, 1000)]
    assert sum(b["white_share"] for b in bands) == pytest.approx(1.0)
    assert sum(b["power_share"] for b in bands) == pytest.approx(1.0, abs=1e-12)
    assert clip_bands(DEFAULT_BANDS, 50.0) == [(0.0, 50.0)]
    with pytest.raises(ValueError, match="lo must be < hi"):
        clip_bands([(500, 100)], 1000.0)


def test_nyquist_bin_counted_once():
    # n even: the Nyquist bin (f_s/2) belongs to the last band only; a tone there is all in it
    n, fs = 1000, 1000.0
    t = np.arange(n) / fs
    r = np.cos(np.pi * fs * t)          # (−1)^i, at 500 Hz = f_N
    f, p = periodogram(r, fs)
    out = band_shares(f, p, [(0.0, 250.0), (250.0, 500.0)], 500.0)
    assert [b["power_share"] for b in out] == pytest.approx([0.0, 1.0], abs=1e-12)


def test_offset_reported_and_kept_out_of_bands():
    # residual = noise (σ) + 3σ offset: the mean carries 9/(9 + 1) of the mean square
    t, ang = _record()
    rng = np.random.default_rng(4)
    r = rng.normal(0.0, 1.0, t.size) + 3.0
    a = _adequacy(t, ang, r)
    ch = a["channels"][CH]
    assert ch["mean_m_s2"] == pytest.approx(3.0, abs=5 / math.sqrt(t.size))
    assert ch["mean_share"] == pytest.approx(0.9, abs=0.01)
    assert ch["bands"][0]["power_share"] == pytest.approx(0.01, abs=0.005)   # white, not the offset
    assert "constant offset" in a["messages"][1]


def test_json_round_trip(white):
    a = white[-1]
    s = json.dumps(a, allow_nan=False)
    assert json.loads(s) == a
    # an exact fit (no residual power) and an empty segment stay JSON-clean
    deg = np.linspace(0.5, 179.5, 360)                  # the second half-revolution has no samples
    t = np.arange(deg.size) * 1e-4
    z = _adequacy(t, np.radians(deg), np.zeros(deg.size), chi2=0.0)
    assert json.loads(json.dumps(z, allow_nan=False)) == z
    assert z["channels"][CH]["bands"][0]["power_share"] is None
    assert z["channels"][CH]["segments"][30]["n"] == 0 and z["channels"][CH]["segments"][30]["rms_m_s2"] is None


def test_input_errors():
    t, ang = _record(n=100)
    y = np.zeros(t.size)
    with pytest.raises(ValueError, match="no noise level"):
        model_adequacy(t, ang, {CH: y}, {CH: y}, {}, 1.0, 1.1)
    with pytest.raises(ValueError, match="not fitted"):
        model_adequacy(t, ang, {CH: y}, {}, {CH: 1.0}, 1.0, 1.1)
    with pytest.raises(ValueError, match="positive"):
        model_adequacy(t, ang, {CH: y}, {CH: y}, {CH: 0.0}, 1.0, 1.1)
    t2 = t.copy()
    t2[50] += 0.3 / FS
    with pytest.raises(ValueError, match="not uniformly sampled"):
        model_adequacy(t2, ang, {CH: y}, {CH: y}, {CH: 1.0}, 1.0, 1.1)
    with pytest.raises(ValueError, match="samples of time"):
        model_adequacy(t, ang, {CH: y[:-1]}, {CH: y[:-1]}, {CH: 1.0}, 1.0, 1.1)


def test_figure_one_axis_per_channel():
    t, ang, r, _ = _burst()
    rng = np.random.default_rng(6)
    chans = ["a_y3 [m/s^2]", "a_x3 [m/s^2]"]
    measured = {c: rng.normal(size=t.size) for c in chans}
    fitted = {chans[0]: measured[chans[0]] + r, chans[1]: measured[chans[1]] + 0.1 * rng.normal(size=t.size)}
    sigma = {chans[0]: 0.5, chans[1]: 0.1}
    a = model_adequacy(t, ang, measured, fitted, sigma, 12.3, 1.1)
    fig = plot_residuals(ang, measured, fitted, sigma, a)
    assert len(fig.axes) == 2
    for ax, c in zip(fig.axes, chans):
        assert ax.get_xlabel() == "crank angle [deg]"
        assert ax.get_ylabel() == f"{c.split(' [')[0]} residual [m/s$^2$]"
        assert ax.get_xlim() == (0.0, 360.0)
    assert "reduced χ² 12.3" in fig._suptitle.get_text()
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert {"residual", "segment RMS", "±σ", "±3σ", "worst segments"} <= set(labels)
    # the second channel is noise at its σ: no segment is a notable misfit, none is shaded
    assert "worst segments" not in fig.axes[1].get_legend_handles_labels()[1]
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    assert buf.getvalue()[:4] == b"\x89PNG"
