r"""Long records: load a 60-s, 51.2-kHz, 3-channel CSV (3 M rows) and fit it in bounded memory and time.

Issue 10, item 3. The record is what a monitoring system writes: ``time [s]``, ``a_y3 [m/s^2]``,
``a3 [m/s^2]``, no crank-angle column, the time column printed with 9 significant digits (so it
looks irregular to an interval test: at t > 10 s the last digit is 1e-7 s, 0.5 % of the interval).
It is made like this: the contact-guide DAE at the truth (the shipped sample's: d = 0.24 mm,
m3 = 72 kg, E = 1.85e11 Pa, phase 30°) is sampled noise-free at 51.2 kHz over 31 revolutions —
exactly 192 000 samples at 496 rpm, so the block tiles without a seam — by
:func:`xh_dae.estimation.synthesize` (what ``xh-synth`` runs), the block is repeated 16 times
(60 s, 3 072 000 rows) and white noise of 5 % of each channel's RMS is drawn for every sample.

Measured, in one run:

1. ``load_3M_rows_s`` — :func:`~xh_dae.estimation.load_dataset` of the record (best of
   ``--load-repeats``);
2. ``fit_3M_rows_s`` — ``xh-fit long.csv`` as a subprocess (default options: the default window,
   the revolution-to-revolution spread), wall time of the process;
3. ``fit_default_window_s`` — the same ``xh-fit`` on a short file holding only the rows of the
   default window (written from the record's own text, so the data are identical), and the ratio;
4. ``peak_rss_gb`` — the largest peak resident memory (``VmHWM``) of the loading process and of
   the two ``xh-fit`` processes, each reported by the process itself (the record's generation, in
   this process, does not count).

The load is timed in a child process too (``load_dataset``, the same call ``xh-fit`` makes).

Both fits see the same samples; their estimates agree to the optimiser's tolerance (the short file's
time column, printed to 9 digits below 1 s, passes the interval test and is rebuilt from its end
points, the record's is the least-squares clock: times differ by ~1e-10 relative, and the fits stop
~0.03 standard errors apart). A first, untimed ``xh-fit`` fills the compiled-code cache
so that neither timed run compiles. The machine is shared: the load average is printed.

Usage::

    python benchmarks/bench_io.py [--seconds 60] [--rate 51200] [--keep DIR]

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TRUTH = {"subsidence": 2.4e-4, "reciprocating_mass": 72.0, "rod_youngs_modulus": 1.85e11}
PHASE_DEG = 30.0
NOISE = 0.05
#: revolutions of the noise-free block: 31 revolutions at 496 rpm are 192 000 samples at 51.2 kHz
BLOCK_REVOLUTIONS = 31


def make_record(path: Path, seconds: float = 60.0, rate: float = 51_200.0, seed: int = 0) -> dict:
    """Write the long record (module doc); returns what was written."""
    from xh_dae.estimation import synthesize
    from xh_dae.parameters import load_parameter_set

    params = load_parameter_set("default").updated(TRUTH)
    period = 60.0 / params["speed_rpm"]
    block_n = BLOCK_REVOLUTIONS * period * rate
    if abs(block_n - round(block_n)) > 1e-6:
        raise SystemExit(f"{BLOCK_REVOLUTIONS} revolutions are {block_n} samples at {rate} Hz: not an integer, "
                         "the tiled record would have a seam")
    block_n = int(round(block_n))
    t0 = time.perf_counter()
    table, truth = synthesize(params, noise=0.0, rate=rate, cycles=BLOCK_REVOLUTIONS,
                              phase=math.radians(PHASE_DEG), crank_angle=False)
    synth_s = time.perf_counter() - t0
    block = table.iloc[:block_n]
    n = int(round(seconds * rate))
    reps = math.ceil(n / block_n)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    cols = {}
    for c in ("a_y3 [m/s^2]", "a3 [m/s^2]"):
        clean = np.tile(block[c].to_numpy(), reps)[:n]
        sigma = NOISE * float(np.sqrt(np.mean(clean ** 2)))
        cols[c] = clean + sigma * rng.standard_normal(n)
    t1 = time.perf_counter()
    with open(path, "w") as fh:
        fh.write("time [s],a_y3 [m/s^2],a3 [m/s^2]\n")
        chunk = 200_000
        for i in range(0, n, chunk):
            sl = slice(i, min(i + chunk, n))
            rows = np.column_stack([t[sl], cols["a_y3 [m/s^2]"][sl], cols["a3 [m/s^2]"][sl]])
            np.savetxt(fh, rows, fmt=("%.9g", "%.7g", "%.7g"), delimiter=",")
    return {"rows": n, "rate_Hz": rate, "seconds": seconds, "synthesize_s": synth_s,
            "write_s": time.perf_counter() - t1, "bytes": path.stat().st_size}


def head_rows(src: Path, dst: Path, rows: int) -> None:
    """The header and the first ``rows`` data rows of ``src`` (the same text) into ``dst``."""
    with open(src) as fi, open(dst, "w") as fo:
        fo.write(fi.readline())
        for _, line in zip(range(rows), fi):
            fo.write(line)


#: peak resident memory [kB] of this process: VmHWM (reset by exec; ``ru_maxrss`` of a child
#: started by fork + exec also counts the parent's memory at the fork, which is this script's record)
_PEAK = ("def _peak_kb():\n"
         "    for line in open('/proc/self/status'):\n"
         "        if line.startswith('VmHWM:'):\n"
         "            return int(line.split()[1])\n"
         "    import resource\n"
         "    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n")
#: ``xh-fit`` in a child process that reports its own peak resident memory
_FIT = (_PEAK + "import sys\n"
        "from xh_dae.cli.fit import main\n"
        "code = main(sys.argv[1:])\n"
        "sys.stderr.write('\\nBENCH_MAXRSS_KB %d\\n' % _peak_kb())\n"
        "sys.exit(code)\n")
#: ``load_dataset`` in a child process: load time (best of N) and the process's peak memory
_LOAD = (_PEAK + "import json, sys, time\n"
         "from xh_dae.estimation import load_dataset\n"
         "times = []\n"
         "for _ in range(int(sys.argv[3])):\n"
         "    t0 = time.perf_counter(); data = load_dataset(sys.argv[1], period=float(sys.argv[2]))\n"
         "    times.append(time.perf_counter() - t0)\n"
         "w = data.window(float(sys.argv[2]))\n"
         "print(json.dumps({'times': times, 'n': data.n, 'rate': data.sample_rate, 'clock': data.clock,\n"
         "                  'warnings': data.warnings, 'window_samples': w.n, 'maxrss_kb': _peak_kb()}))\n")


def run_load(path: Path, period: float, repeats: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", _LOAD, str(path), repr(period), str(repeats)],
                          capture_output=True, text=True, check=False)
    if proc.returncode:
        print(proc.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"loading {path} failed (exit {proc.returncode})")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_fit(data: Path, out: Path, cache: Path, extra=()) -> dict:
    env = dict(os.environ, XH_DAE_CACHE_DIR=str(cache))
    cmd = [sys.executable, "-c", _FIT, str(data), "--out", str(out), "--force", "--json", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    summary = json.loads(proc.stdout) if proc.stdout.strip() else {}
    if proc.returncode not in (0, 1) or not summary:
        print(proc.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"xh-fit {data} failed (exit {proc.returncode})")
    rss = [int(ln.split()[1]) for ln in proc.stderr.splitlines() if ln.startswith("BENCH_MAXRSS_KB ")]
    return {"wall_s": wall, "exit_code": proc.returncode, "summary": summary,
            "peak_rss_gb": rss[-1] / 1024 ** 2 if rss else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=51_200.0)
    ap.add_argument("--load-repeats", type=int, default=2)
    ap.add_argument("--keep", default=None, help="keep the work files in this directory")
    ap.add_argument("--record", default=None, help="use this record (made by an earlier run) instead of making one")
    args = ap.parse_args(argv)
    from xh_dae.estimation.dataset import DEFAULT_REVOLUTIONS

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_io_"))
    work.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    if args.record:
        long_csv = Path(args.record)
        with open(long_csv) as fh:
            rows = sum(1 for _ in fh) - 1
        made = {"rows": rows, "bytes": long_csv.stat().st_size}
        print(f"record: {long_csv}, {rows} rows, {made['bytes'] / 1e6:.0f} MB (made by an earlier run)")
    else:
        long_csv = work / "long.csv"
        made = make_record(long_csv, args.seconds, args.rate)
        print(f"record: {made['rows']} rows, {args.seconds:g} s at {args.rate:g} Hz, {made['bytes'] / 1e6:.0f} MB "
              f"(synthesised in {made['synthesize_s']:.1f} s, written in {made['write_s']:.1f} s)")
    # 1: load (in a child process, so that its peak memory is its own)
    from xh_dae.parameters import load_parameter_set

    period = 60.0 / load_parameter_set("default")["speed_rpm"]
    ld = run_load(long_csv, period, args.load_repeats)
    load_rss = ld["maxrss_kb"] / 1024 ** 2
    print(f"load: {min(ld['times']):.2f} s (all: {', '.join(f'{x:.2f}' for x in ld['times'])}), {ld['n']} samples "
          f"at {ld['rate']:.6g} Hz, clock: {ld['clock']}, warnings: {len(ld['warnings'])}; peak RSS of the "
          f"loading process {load_rss:.2f} GB")

    # 3 (file): the rows of the default window, the same text
    short_csv = work / "default_window.csv"
    head_rows(long_csv, short_csv, ld["window_samples"])

    cache = Path(tempfile.mkdtemp(prefix="xh_cache_", dir=work))
    run_fit(short_csv, work / "warm", cache, ("--no-plots",))  # fills the compiled-code cache (untimed)
    short = run_fit(short_csv, work / "fit_short", cache)
    long_ = run_fit(long_csv, work / "fit_long", cache)
    s_sum, l_sum = short["summary"], long_["summary"]
    for label, r in (("default window only", short), ("whole 3M-row record", long_)):
        s = r["summary"]
        e = s["estimates"]
        sp = s.get("d_spread") or {}
        print(f"xh-fit {label}: {r['wall_s']:.1f} s wall (fit {s['wall_time_s']:.1f} s), exit {r['exit_code']}, "
              f"{s['n_residuals']} residuals, d = {e['subsidence']['value'] * 1e3:.5f} mm +- "
              f"{e['subsidence']['stderr'] * 1e3:.5f}, m3 = {e['reciprocating_mass']['value']:.3f} kg, "
              f"chi2 {s['chi2_reduced']:.3f}; d spread: "
              + (f"{len(sp.get('blocks', []))} blocks, std {sp['std'] * 1e3:.5f} mm ({sp.get('wall_s', 0):.1f} s)"
                 if sp.get("blocks") else "none"))
    d_short = s_sum["estimates"]["subsidence"]["value"]
    d_long = l_sum["estimates"]["subsidence"]["value"]
    peak = max(load_rss, long_["peak_rss_gb"], short["peak_rss_gb"])
    load1 = os.getloadavg()
    print(f"peak RSS: load {load_rss:.2f} GB, xh-fit on the record {long_['peak_rss_gb']:.2f} GB, on the window "
          f"{short['peak_rss_gb']:.2f} GB")
    print(f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end (2 cores)")
    result = {
        "load_3M_rows_s": min(ld["times"]), "load_target_s": 10.0,
        "fit_3M_rows_s": long_["wall_s"], "fit_default_window_s": short["wall_s"],
        "fit_ratio": long_["wall_s"] / short["wall_s"],
        "peak_rss_gb": peak, "peak_rss_target_gb": 2.0,
        "rows": made["rows"], "default_revolutions": DEFAULT_REVOLUTIONS,
        "window_samples": s_sum["dataset"]["samples"],
        "d_long_mm": d_long * 1e3, "d_short_mm": d_short * 1e3, "d_difference_in_stderr": abs(d_long - d_short) / s_sum["estimates"]["subsidence"]["stderr"],
        "d_spread_std_mm": (l_sum.get("d_spread") or {}).get("std", float("nan")) * 1e3,
        "d_spread_blocks": len((l_sum.get("d_spread") or {}).get("blocks", [])),
        "d_spread_s": (l_sum.get("d_spread") or {}).get("wall_s"),
        "fit_window_only_3M_rows_s": l_sum["wall_time_s"], "fit_window_only_default_s": s_sum["wall_time_s"],
        "exit_codes": [short["exit_code"], long_["exit_code"]],
        "load_average": [load0[0], load1[0]],
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
