"""How long the CLI takes to refuse absurd sizes (in process, after a warm-up pass).

Run: ``.venv/bin/python benchmarks/refusal_times.py``; prints one line per case: seconds, exit
status and the first 100 characters of the error. Every case must be refused (exit 2) long
before anything large is allocated (:mod:`leadfollow.sim.budget`).
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import time

from leadfollow.sim.cli import main

BIG = "99999999999999999999"
C = ["--num", "1", "--den", "1,2,1"]
CASES = [
    ["simulate", "paper", "--followers", "1000000000"],
    ["simulate", "paper", "--followers", BIG],
    ["simulate", "paper", "--followers", "100000"],
    ["simulate", "paper", "--dt", "1e-12"],
    ["simulate", "paper", "--duration", "1e9"],
    ["simulate", "paper", "--duration", "900000"],
    ["sweep", "paper", "--seeds", "1000000000"],
    ["sweep", "paper", "--set", "sim.dt=1e-12"],
    ["sweep", "paper", "--set", "followers.count=1000000000"],
    ["gain", *C, "--edges", f"0-{BIG}"],
    ["gain", *C, "--edges", "0-1,1-2", "--followers", "100000"],
    ["gain", *C, "--edges", "0-1", "--k", "1e308"],
    ["bench", "paper", "--iterations", BIG],
]


def run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, err.getvalue().strip()


def main_() -> None:
    out = tempfile.mkdtemp()
    cases = [c if c[0] == "gain" else [*c, "--out", f"{out}/o"] for c in CASES]
    for argv in cases:  # warm-up: imports
        run(argv)
    for argv in cases:
        t0 = time.perf_counter()
        code, err = run(argv)
        seconds = time.perf_counter() - t0
        label = " ".join(argv[:4])[:40]
        print(f"{seconds:7.3f} s  exit {code}  {label:<40} {err[:100]}")


if __name__ == "__main__":
    main_()
