r"""Trend demo (issue 11 item 2): twelve monthly records of one throw whose subsidence grows, fitted
as a fleet on Dask, and the subsidence trend report with its forecast.

The truth: the default parameter set's machine, recorded on the 15th of every month of 2026 at
08:00 UTC. Its subsidence grows linearly from 0.10 mm (January) to 0.40 mm (December) in time,
plus a month-to-month wander of the wear itself, Gaussian with a standard deviation of 5 µm
(``numpy.random.default_rng(2026)``). Each record also differs in what a real record differs in:
the guide contact's restitution (oil film) uniform in 0.45–0.55 and the sensor noise 4–6 % of each
channel's RMS, both from the same generator, and its own noise seed (the month's number).

Steps (every one a command a user can type; they run in this process):

1. ``xh-synth --set subsidence=D --set restitution=E --noise N --seed K --timestamp ISO
   --out WORK/records/c1-throw1_{timestamp}.csv`` for the twelve months (two revolutions at
   10 kHz each, xh-synth's defaults);
2. ``xh-fit --batch 'WORK/records/*.csv' --out WORK/fits --workers 2`` (Dask, 2 workers);
3. ``xh-report trend WORK/fits --out OUT --force`` (timestamps from ``fleet.csv``, levels from the
   parameter set: alarm 0.3 mm, danger 0.5 mm).

``OUT`` (default ``reports/trend``) also gets ``truth.csv`` (each record's true d) and
``README.md`` (how it was made, the forecast beside the truth's own crossing dates).

Usage (from the repository root; the twelve fits of the committed report took 32 minutes on 2
cores shared with other work, load average about 15)::

    nice python estimation/trend_demo.py [--work xh_out/trend_demo] [--out reports/trend] [--workers 2]
    python estimation/trend_demo.py --report-only   # redraw reports/trend from the fits in --work
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import sys
from pathlib import Path

import numpy as np
import pandas as pd

log = logging.getLogger("trend_demo")

MONTHS = 12
D_START, D_END = 1.0e-4, 4.0e-4  # [m] true subsidence in the first and the last month (the line)
D_WANDER = 5.0e-6                # [m] standard deviation of the wear's month-to-month wander
SEED = 2026


def record_times() -> list[dt.datetime]:
    """The 15th of every month of 2026, 08:00 UTC."""
    return [dt.datetime(2026, m, 15, 8, 0, tzinfo=dt.timezone.utc) for m in range(1, MONTHS + 1)]


def truth_table() -> pd.DataFrame:
    """Each record's time, true subsidence, restitution, noise fraction and seed (module doc)."""
    from xh_dae.timestamps import format_timestamp

    times = record_times()
    sec = np.array([t.timestamp() for t in times])
    rng = np.random.default_rng(SEED)
    line = D_START + (D_END - D_START) * (sec - sec[0]) / (sec[-1] - sec[0])
    d = line + D_WANDER * rng.standard_normal(MONTHS)
    restitution = rng.uniform(0.45, 0.55, MONTHS)
    noise = rng.uniform(0.04, 0.06, MONTHS)
    return pd.DataFrame({"timestamp [UTC]": [format_timestamp(s) for s in sec], "subsidence line [m]": line,
                         "subsidence [m]": d, "restitution [-]": restitution, "noise [-]": noise,
                         "seed": np.arange(1, MONTHS + 1)})


def truth_crossing(level: float) -> str:
    """The date the truth's line reaches ``level`` [m] (ISO date)."""
    from xh_dae.timestamps import format_date

    sec = np.array([t.timestamp() for t in record_times()])
    slope = (D_END - D_START) / (sec[-1] - sec[0])
    return format_date(sec[0] + (level - D_START) / slope)


def main(argv=None) -> int:
    from xh_dae.cli import fit as cli_fit
    from xh_dae.cli import report as cli_report
    from xh_dae.cli import synth as cli_synth
    from xh_dae.io import write_csv, write_text

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="xh_out/trend_demo", help="records and fits (default xh_out/trend_demo)")
    ap.add_argument("--out", default="reports/trend", help="the trend report (default reports/trend)")
    ap.add_argument("--workers", type=int, default=2, help="Dask workers of the batch fit (default 2)")
    ap.add_argument("--report-only", action="store_true",
                    help="skip steps 1-2: redraw the report from the fits already in WORK/fits")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    work, out = Path(args.work), Path(args.out)
    records, fits = work / "records", work / "fits"
    if args.report_only:
        if not (fits / "fleet.json").is_file():
            print(f"trend_demo: --report-only needs the fits in {fits}; run without it first", file=sys.stderr)
            return 2
    else:
        for p in (records, fits):
            if p.exists() and any(p.iterdir()):
                print(f"trend_demo: {p} is not empty; remove it or give another --work", file=sys.stderr)
                return 2
    truth = truth_table()
    commands = []
    for row in truth.itertuples(index=False):
        argv_s = ["--set", f"subsidence={row[2]!r}", "--set", f"restitution={row[3]!r}", "--noise", f"{row[4]:.4f}",
                  "--seed", str(row[5]), "--timestamp", row[0], "--out", str(records / "c1-throw1_{timestamp}.csv"),
                  "-q"]
        commands.append("xh-synth " + " ".join(argv_s))
        if not args.report_only:
            rc = cli_synth.main(argv_s)
            if rc:
                return rc
    fit_argv = ["--batch", str(records / "*.csv"), "--out", str(fits), "--workers", str(args.workers), "-q"]
    commands.append("xh-fit " + " ".join(fit_argv))
    if not args.report_only:
        rc = cli_fit.main(fit_argv)
        log.info("batch fit exit code %d", rc)
    fleet = json.loads((fits / "fleet.json").read_text())
    rep_argv = ["trend", str(fits), "--out", str(out), "--force", "--json"]
    commands.append("xh-report " + " ".join(rep_argv))
    rc_trend = cli_report.main(rep_argv)
    summary = json.loads((out / "summary.json").read_text())
    write_csv(out / "truth.csv", truth, float_format="%.9g")
    write_text(out / "README.md", readme(summary, commands, fleet, rc_trend))
    log.info("trend report exit code %d; wrote %s", rc_trend, out)
    return 0


def readme(summary: dict, commands: list[str], fleet: dict, rc_trend: int) -> str:
    """``README.md`` of the committed demo report: how it was made and the forecast beside the truth."""
    lines = ["# Subsidence trend demo (`estimation/trend_demo.py`)", "",
             "Twelve monthly synthetic records of one throw (default parameter set), true subsidence growing",
             f"linearly from {D_START * 1e3:.2f} to {D_END * 1e3:.2f} mm over 2026 with a {D_WANDER * 1e6:g} µm "
             "month-to-month wander, fitted with",
             "`xh-fit --batch` on 2 Dask workers, then `xh-report trend`. Open [`index.html`](index.html).", "",
             "Made by `nice python estimation/trend_demo.py` (from the repository root), which ran:", "", "```"]
    lines += [commands[0], "... (one xh-synth per month, see truth.csv)", *commands[-2:], "```", "",
              f"Batch fit: exit code {fleet['exit_code']}, statuses {fleet['counts']}, {fleet['wall_time_s']:.0f} s wall "
              f"on {fleet['runner'].get('workers', '?')} Dask workers (2 shared cores). Trend report: exit code "
              f"{rc_trend}.", "",
              "To redraw the report from the fits: `xh-report trend xh_out/trend_demo/fits --out reports/trend "
              "--force`.", "", "| level | level [mm] | forecast (trend) | 95 % interval | truth's line reaches it |",
              "|---|---|---|---|---|"]
    for f in summary.get("forecasts", []):
        lines.append(f"| {f['level']} | {f['level_m'] * 1e3:.3f} | {f['text']} | {f['interval_text']} | "
                     f"{truth_crossing(f['level_m'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
