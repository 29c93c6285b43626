"""What the study scripts of ``estimation/`` share about a run: its commit, its configuration's
hash, and the checkpoint that lets a stopped run resume (``--resume`` / ``--restart``).

A study's fits take minutes each and a run hours; every finished fit is appended to a
checkpoint file in the output directory (:class:`xh_dae.parallel.Checkpoint`), which is reused
only by a run of the same commit and configuration, and deleted once the outputs are written.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent


def commit() -> str:
    """The repository's short commit, ``+dirty`` if tracked files differ from it (``unknown`` outside git)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=HERE,
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def config_hash(cfg: dict) -> str:
    """A short SHA-256 of the configuration as run (keys sorted)."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:12]


def add_checkpoint_arguments(ap: argparse.ArgumentParser, file: str) -> None:
    """``--resume`` and ``--restart`` (``file``: the checkpoint's name in the output directory)."""
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help=f"continue a stopped run from its checkpoint (OUT/{file}): its finished fits are not run "
                        "again (same commit and config only)")
    g.add_argument("--restart", action="store_true", help="discard the checkpoint of a stopped run and start afresh")


def open_checkpoint(ap: argparse.ArgumentParser, args, path: Path, cfg: dict, key, run_commit: str):
    """The run's :class:`~xh_dae.parallel.Checkpoint` and how many fits it already holds.

    A checkpoint that exists without ``--resume``/``--restart``, or that another commit or
    configuration wrote, is a usage error (``ap.error``: exit 2, the message names the fix).
    """
    from xh_dae.parallel import Checkpoint, CheckpointError

    try:
        ck = Checkpoint.start(path, f"{run_commit} config {config_hash(cfg)}", key=key, resume=args.resume,
                              restart=args.restart)
        return ck, len(ck.load())
    except CheckpointError as e:
        ap.error(str(e))
