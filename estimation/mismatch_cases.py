"""Re-fit chosen cases of the mismatch study with other fit settings (a what-if, one JSON line per case).

Run from the repository root, e.g. the crosshead mass fitted apart from the reciprocating mass::

    python estimation/mismatch_cases.py --set study --cases 4,20,27 \
        --fit subsidence,reciprocating_mass,rod_bending_stiffness,crosshead_mass

The cases are the study's own (``estimation/mismatch.toml``, :func:`mismatch_study.draw_cases`) and
each is fitted by :func:`mismatch_study.run_case`, so only the fitted names differ from the study.
Nothing is written to ``reports/``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import mismatch_study as ms  # noqa: E402  (the study script beside this one)

KEEP = ("set", "case", "class", "perturbation", "d_true [m]", "d_est [m]", "d_ci_lo [m]", "d_ci_hi [m]",
        "m3_true [kg]", "m3_est [kg]", "crosshead_mass [kg]", "exit_code", "chi2_reduced", "wall_s",
        "simulations", "status", "error")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(HERE / "mismatch.toml"))
    ap.add_argument("--set", dest="which", choices=("study", "holdout"), default="study")
    ap.add_argument("--cases", required=True, help="comma-separated case numbers of the set")
    ap.add_argument("--fit", default=None, metavar="NAME,NAME", help="fitted parameters (default: the library's)")
    args = ap.parse_args(argv)
    with open(args.config, "rb") as fh:
        cfg = tomllib.load(fh)
    ids = {int(x) for x in args.cases.split(",")}
    cases = [c for c in ms.draw_cases(cfg, args.which) if c["case"] in ids and c["set"] == args.which]
    if len(cases) != len(ids):
        ap.error(f"--cases {args.cases}: the {args.which} set has cases 0-{len(ms.draw_cases(cfg, args.which)) - 1}")
    fit_cfg = dict(cfg.get("fit") or {})
    if args.fit:
        fit_cfg["names"] = args.fit.split(",")
    for case in cases:
        row = ms.run_case({"case": case, "study": cfg["study"], "fit": fit_cfg})
        out = {k: row.get(k) for k in KEEP}
        out.update({k: v for k, v in row.items() if k.startswith("est ")})
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
