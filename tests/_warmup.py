"""Compile the step loop's kernels before the test workers need them (started by conftest.py).

On a cold numba cache (a fresh clone, or after an edit of a kernel file) the first compiled run
in a process compiles the step loop: about 40 s of CPU for each dimension. Under
``pytest -n 2`` conftest.py starts ``python tests/_warmup.py 2`` and ``... 3`` while the
workers import and collect the tests, so the two specializations compile at once on the two
cores; a worker that needs one of them meanwhile waits for it (:mod:`_numba_lock`) and loads it
from the cache. Each run is a few steps of the paper scenario (2-D) or of the 3-D scene of
tests/test_simulate.py::test_3d_run, with a short planner budget. Nothing here is a test: a
failure only means the workers compile for themselves, so this script exits 0 regardless.
"""

from __future__ import annotations

import sys
import warnings

import _numba_lock


def _scenario(dim: int):
    from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides

    paper = load_scenario("paper")
    over = {"sim.duration": 0.05, "planner.iterations": 1500}
    if dim == 2:
        return with_overrides(paper, over)
    data = paper.to_dict()
    data["workspace"] = {
        "bounds": [[0, 0, 0], [20, 20, 20]],
        "obstacles": [{"center": [10, 10, 10], "radius": 2.5}],
    }
    data["leader"].update(start=[1, 1, 1], goal=[19, 19, 19])
    data["followers"]["spawn_box"] = [[0, 0, 0], [4, 4, 4]]
    data["planner"].update(clearance=1.0)
    return with_overrides(scenario_from_dict(data), over)


def main(argv: list[str]) -> int:
    _numba_lock.install()
    try:
        from leadfollow.sim.simulate import simulate

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for dim in argv or ["2", "3"]:
                simulate(_scenario(int(dim)))
    except Exception as exc:  # a warm-up never fails the run (module docstring)
        print(f"warm-up skipped: {type(exc).__name__}: {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
