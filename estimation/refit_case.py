"""Refit one case of the recovery or the mismatch study, with the study's own code, and log it.

A study's row says how a fit ended; to see why, refit that one case alone with the fit's log at
INFO (every start, every valley neighbour, the profile)::

    python estimation/refit_case.py recovery 12 --config estimation/holdout.toml
    python estimation/refit_case.py mismatch 5 --set holdout

The record is made exactly as in the study (the same truth, noise seed and phase from the
config's seed), and the fit is the study's ``run_case``, so the printed row is the study's row of
that case (up to wall times). Nothing is written. ``--fit-option KEY=VALUE`` (repeatable) adds a
keyword of :func:`xh_dae.estimation.fit` for a what-if (e.g. ``gain=false``); say so when quoting
the result, since it is then not the study's fit.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _value(text: str):
    """A ``--fit-option`` value: JSON if it parses (numbers, true/false, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", choices=("recovery", "mismatch"))
    ap.add_argument("case", type=int, help="truth id (recovery) or case number (mismatch), as in the study's CSV")
    ap.add_argument("--config", default=None, help="the study's config (default: config.toml / mismatch.toml)")
    ap.add_argument("--set", dest="which", choices=("study", "holdout"), default=None,
                    help="mismatch set (default: study)")
    ap.add_argument("--noise", type=float, default=None, help="recovery noise level (default: the config's first)")
    ap.add_argument("--fit-option", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING"))
    args = ap.parse_args(argv)
    if args.study == "recovery" and args.which is not None:
        ap.error("--set applies to the mismatch study; the recovery hold-out is --config estimation/holdout.toml")
    if args.study == "mismatch" and args.noise is not None:
        ap.error("--noise applies to the recovery study; a mismatch case has its own noise")
    args.which = args.which or "study"
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    extra = {}
    for kv in args.fit_option:
        if "=" not in kv:
            ap.error(f"--fit-option {kv!r} is not KEY=VALUE (e.g. gain=false)")
        k, v = kv.split("=", 1)
        extra[k] = _value(v)
    level = getattr(logging, args.log_level)
    if args.study == "recovery":
        import recovery_study as rs

        cfg = tomllib.loads(Path(args.config or HERE / "config.toml").read_text(encoding="utf-8"))
        levels = [float(v) for v in cfg["study"]["noise_levels"]]
        noise = levels[0] if args.noise is None else args.noise
        if not any(math.isclose(noise, x) for x in levels):
            ap.error(f"--noise {noise:g} is not a noise level of the config ({levels})")
        found = [it for it in rs.study_items(cfg) if it["truth_id"] == args.case and math.isclose(it["noise"], noise)]
        if not found:
            ap.error(f"truth {args.case} is not in the config's {cfg['study']['truths']} truths "
                     f"(0 .. {cfg['study']['truths'] - 1})")
        study = dict(found[0]["study"])
        study["fit_options"] = {**study.get("fit_options", {}), **extra}
        item = {**found[0], "study": study, "log_level": level}
        row = rs.run_case(item)
    else:
        import mismatch_study as ms

        cfg = tomllib.loads(Path(args.config or HERE / "mismatch.toml").read_text(encoding="utf-8"))
        found = [it for it in ms.study_items(cfg, ms.draw_cases(cfg, args.which)) if it["case"]["case"] == args.case]
        if not found:
            ap.error(f"no case {args.case} in the {args.which} set of the config")
        row = ms.run_case({**found[0], "fit": {**found[0]["fit"], **extra}, "log_level": level})
    print(json.dumps(row, default=str, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
