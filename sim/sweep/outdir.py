"""A sweep's output directory: its manifest ``DIR/sweep.json`` (which study the directory
holds; another sweep into it is refused) and its lock (one sweep writes to it at a time).

Examples
--------
>>> MANIFEST, LOCK
('sweep.json', '.sweep.lock')
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path

from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import write_json
from leadfollow.sim.sweep.grid import Sweep
from leadfollow.sim.sweep.journal import JOURNAL

__all__ = ["LOCK", "MANIFEST", "check_out", "exclusive"]

#: The manifest's file name.
MANIFEST = "sweep.json"
#: The lock file's name.
LOCK = ".sweep.lock"


def check_out(sweep: Sweep, out: Path, *, write: bool) -> None:
    """Check the manifest (refuse a directory holding another sweep); with ``write``, create
    it when missing."""
    manifest = out / MANIFEST
    fp = sweep.fingerprint()
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text("utf-8"))
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("fingerprint") != fp:
            raise ScenarioError(
                "--out",
                str(out),
                "an empty directory or one holding this same sweep (it holds a sweep of "
                f"{old.get('scenario_name', '?')!r} over {old.get('keys', '?')}, seeded="
                f"{old.get('seeded', '?')}, plan={old.get('plan', '?')}; "
                "use another --out)",
            )
        return
    if (out / JOURNAL).exists():
        raise ScenarioError("--out", str(out), f"a directory whose {JOURNAL} has a {MANIFEST}")
    if not write:
        return
    write_json(
        manifest,
        {
            "fingerprint": fp,
            "scenario_name": sweep.base.name,
            "keys": list(sweep.keys),
            "seeded": sweep.seeded,
            "plan": sweep.plan,
            "scenario": sweep.base.to_dict(),
        },
    )


@contextlib.contextmanager
def exclusive(out: Path) -> Iterator[None]:
    """Hold the directory's lock (``flock``) for the block; refuse when another sweep holds it."""
    import fcntl

    fh = open(out / LOCK, "w")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ScenarioError(
                "--out", str(out), "a directory no other sweep is writing to"
            ) from None
        yield
    finally:
        fh.close()
