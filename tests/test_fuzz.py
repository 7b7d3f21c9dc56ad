"""A mutation fuzzer over the built-in scenarios: ``scenario check`` and ``simulate`` agree.

Each example takes a built-in scenario, made small so an admitted run is cheap (``sim.duration``
0.05 s, at most 40 followers, the paper's RRT* at 1 500 iterations and one run, the exact
planner for the others), and mutates it once the way a user's typo or a script's bug would:
a deleted key or section, an unknown key, a value of the wrong type, a huge, tiny, non-finite
or out-of-range number (integers beyond the float range and beyond Python's 4 300-digit limit
included), or a long list. The mutated file is written as TOML and run through the CLI in
process, ``scenario check FILE`` and ``simulate FILE --duration 0.05 --no-figures --out DIR``
(without ``--duration`` when the mutation is ``sim.duration`` itself, which both must then read).
Each must

* exit 0, 1 or 2 (no traceback: any other exception fails the example),
* write at most one line on stderr (a warning Python would print counts as a line),
* finish within :data:`TIME_BOUND` seconds (a hang guard: every admitted run is small), and

the two must agree: both refuse with exit 2 naming the same field, or both admit the scenario
(``check`` exits 0, ``simulate`` 0, or 1 for a run that failed, e.g. no path found).

The draw is derandomized (the same examples every run) and bounded (:data:`EXAMPLES`).
"""

from __future__ import annotations

import contextlib
import io
import math
import re
import resource
import signal
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from leadfollow.sim.cli import main
from leadfollow.sim.scenario import builtin_names, dumps_toml, load_scenario, with_overrides
from leadfollow.sim.scenario.fields import echo

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ompl")]

#: Examples per run (each runs two commands, ~1 s together once numba has compiled).
EXAMPLES = 30
#: Wall-clock bound of one command on these small scenarios (a hang guard, not a timing).
TIME_BOUND = 120
DURATION = "0.05"
#: Address-space bound of the commands (``ulimit -v``, which the memory budget reads): a mutation
#: that admits a run as large as the machine's free memory (e.g. ``followers.count`` near its cap)
#: is refused by the budget instead of filling the test machine.
MEMORY_BOUND = 12 * 2**30

# --------------------------------------------------------------------------- the base scenarios


def _small(name: str) -> dict[str, Any]:
    """A built-in scenario made cheap to run (module docstring)."""
    sc = load_scenario(name)
    over: dict[str, Any] = {"sim.duration": float(DURATION)}
    if sc.followers.count > 40:
        over["followers.count"] = 40
    if name == "paper":
        over |= {"planner.iterations": 1500, "planner.restarts": 1}
    else:
        over["planner.algorithm"] = "exact"
    return with_overrides(sc, over).to_dict()


BASES = {name: _small(name) for name in builtin_names()}

Path_ = tuple[Any, ...]


def _paths(node: Any, prefix: Path_ = ()) -> list[tuple[Path_, Any]]:
    """Every ``(path, value)`` below ``node``: tables, lists and leaves (lists: first 3 items)."""
    out: list[tuple[Path_, Any]] = []
    items = node.items() if isinstance(node, dict) else enumerate(node[:3])
    for key, value in items:
        path = (*prefix, key)
        out.append((path, value))
        if isinstance(value, dict | list):
            out += _paths(value, path)
    return out


PATHS = {name: _paths(data) for name, data in BASES.items()}

# --------------------------------------------------------------------------- the mutations

NUMBERS: list[Any] = [
    0,
    -1,
    0.5,
    -1e-300,
    5e-324,
    1e-308,
    1e308,
    -1e308,
    math.nan,
    math.inf,
    -math.inf,
    10**400,  # beyond the float range
    -(10**400),
    10**5000,  # beyond Python's int-str limit: tomllib cannot read it
    2**63,
    2**64 - 1,
    2**64,
]
#: Valid in many places but extreme: not for ``sim.dt`` or ``sim.duration``, where they would
#: admit runs of up to 10^8 steps.
EXTREME: list[Any] = [1e-6, 1e6, 1e9, 1e12, 1e15]
WRONG_TYPES: list[Any] = ["text", "", True, False, [1, 2], [], {"a": 1}, 1, 1.5, [[1, 2], [3]]]
LONG = [101, 1001, 20_001]


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number"
    return type(value).__name__


def _set(data: dict[str, Any], path: Path_, value: Any, *, delete: bool = False) -> None:
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@st.composite
def mutations(draw: st.DrawFn) -> tuple[str, str, Path_, Any, dict[str, Any]]:
    """``(scenario, operation, path, new value, mutated data)``.

    The choices are made with a random generator hypothesis draws (uniform over the paths, where
    ``sampled_from`` would favour the first ones), so the examples cover every section.
    """
    import copy

    rnd = draw(st.randoms(use_true_random=False))
    name = rnd.choice(sorted(BASES))
    data = copy.deepcopy(BASES[name])
    paths = PATHS[name]
    op = rnd.choice(["delete", "unknown", "type", "number", "number", "long"])
    if op == "unknown":
        tables = [p for p, v in paths if isinstance(v, dict)] + [()]
        path = (*rnd.choice(tables), rnd.choice(["colour", "dt", "k_"]))
        value: Any = rnd.choice([1, "x", [1.0]])
        if path[:-1] and path[-1] in _at(data, path[:-1]):
            path = (*path[:-1], "colour")
    else:
        candidates = {
            "delete": paths,
            "type": paths,
            "number": [(p, v) for p, v in paths if _kind(v) in ("number", "bool")],
            "long": [(p, v) for p, v in paths if isinstance(v, list)],
        }[op]
        path, old = rnd.choice(candidates)
        if op == "type":
            value = rnd.choice([w for w in WRONG_TYPES if _kind(w) != _kind(old)])
        elif op == "number":
            timing = path in (("sim", "dt"), ("sim", "duration"))
            value = rnd.choice(NUMBERS if timing else NUMBERS + EXTREME)
        elif op == "long":
            value = [old[0] if old else 1.0] * rnd.choice(LONG)
        else:
            value = None
    _set(data, path, value, delete=op == "delete")
    return name, op, path, value, data


def _at(data: dict[str, Any], path: Path_) -> Any:
    node: Any = data
    for key in path:
        node = node[key]
    return node


def _case(name: str, op: str, changes: dict[Path_, Any]) -> tuple[str, str, Path_, Any, dict]:
    """An explicit example: ``changes`` applied to a base scenario (the first one reported)."""
    import copy

    data = copy.deepcopy(BASES[name])
    for path, value in changes.items():
        _set(data, path, value)
    path, value = next(iter(changes.items()))
    return name, op, path, value, data


#: Mutations found by hand or by earlier fuzzing (issue 17), run as their own cases.
SEAL_START = [{"center": [10.0, 0.0], "radius": 9.5}, {"center": [0.0, 10.0], "radius": 9.5}]
KNOWN = [
    _case("paper", "number", {("control", "mu_b"): 0}),  # valid: 0 switches it off
    _case("paper", "number", {("control", "rho"): 1e-6}),  # no follower hears the leader
    _case("maze", "number", {("control", "controller", "den", 0): 1e9}),
    _case(  # two disks seal the start's corner off the goal
        "paper",
        "type",
        {
            ("workspace", "obstacles"): SEAL_START,
            ("followers", "spawn_box"): [[0.0, 0.0], [3.0, 3.0]],
            ("planner", "clearance"): 0.0,
        },
    ),
    _case("paper", "type", {("control", "controller"): {"num": [1.0], "den": [1e308] * 3}}),
    _case("paper", "number", {("followers", "spacing"): 1e308}),
    _case("paper", "number", {("control", "k"): 10**400}),
    _case("paper", "number", {("sim", "dt"): 10**5000}),
    _case("paper", "long", {("control", "controller", "den"): [1.0] * 100}),
    _case("paper", "number", {("planner", "seed"): 2**64 - 1}),
]

# --------------------------------------------------------------------------- running the CLI


@pytest.fixture(scope="module", autouse=True)
def _kernels_ready():
    """Run each base scenario once before the timed commands: on a cold numba cache (a fresh
    clone) the first run compiles the step loop, minutes of CPU on a loaded machine, which the
    hang guard (:data:`TIME_BOUND`, one command) is not meant to time."""
    from leadfollow.sim.scenario import scenario_from_dict
    from leadfollow.sim.simulate import simulate

    for data in BASES.values():
        assert simulate(scenario_from_dict(data)).summary.steps > 0


class _Hang(BaseException):
    """A command ran past :data:`TIME_BOUND` (raised by the alarm)."""


def _alarm(signum: int, frame: object) -> None:
    raise _Hang


def _run(argv: list[str]) -> tuple[int, list[str]]:
    """``main(argv)`` in process -> (status, stderr lines, warnings counted as lines)."""
    err, out = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIME_BOUND)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (min(MEMORY_BOUND, hard), hard))
    try:
        with (
            warnings.catch_warnings(record=True) as caught,
            contextlib.redirect_stderr(err),
            contextlib.redirect_stdout(out),
        ):
            warnings.simplefilter("always")
            try:
                code = main(argv)
            except SystemExit as exc:
                code = int(exc.code or 0)
    except _Hang:
        pytest.fail(f"{argv[:2]} still running after {TIME_BOUND} s")
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    lines = err.getvalue().strip().splitlines()
    lines += [f"{w.category.__name__}: {w.message}" for w in caught]
    return code, lines


def _field(lines: list[str]) -> str | None:
    m = re.search(r"(?:error|failed): (.+?): got ", lines[0]) if lines else None
    return m.group(1) if m else None


@contextlib.contextmanager
def _unlimited_digits():
    """Let ``dumps_toml`` write integers beyond Python's 4 300-digit default limit."""
    old = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        yield
    finally:
        sys.set_int_max_str_digits(old)


@settings(
    max_examples=EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutations())
def test_check_and_simulate_agree_on_mutated_scenarios(mutation):
    event(mutation[1])
    event("refused" if _agree(mutation) == 2 else "admitted")


@pytest.mark.parametrize(
    "mutation", KNOWN, ids=[f"{m[0]}:{'.'.join(map(str, m[2]))}={echo(m[3])!r:.30}" for m in KNOWN]
)
def test_check_and_simulate_agree_on_known_mutations(mutation):
    _agree(mutation)


def _agree(mutation: tuple[str, str, Path_, Any, dict[str, Any]]) -> int:
    """Run ``scenario check`` and ``simulate`` on the mutated file (module docstring); the
    exit status of ``check``."""
    name, op, path, value, data = mutation
    where = ".".join(map(str, path)) or "<top>"
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "mutated.toml"
        with _unlimited_digits():
            file.write_text(dumps_toml(data))
        check, check_err = _run(["scenario", "check", str(file)])
        short = [] if path in ((), ("sim",), ("sim", "duration")) else ["--duration", DURATION]
        sim, sim_err = _run(["simulate", str(file), *short, "--no-figures", "--out", f"{tmp}/o"])
    label = f"{name}: {op} {where} = {repr(echo(value))[:60]}"
    for cmd, code, lines in (("check", check, check_err), ("simulate", sim, sim_err)):
        assert code in (0, 1, 2), (label, cmd, code, lines)
        assert len(lines) <= 1, (label, cmd, lines)
        assert code == 0 or len(lines) == 1, (label, cmd, "no message", lines)
    if check == 2 or sim == 2:
        assert check == sim == 2 and _field(check_err) == _field(sim_err), (
            label,
            check_err,
            sim_err,
        )
    else:
        assert check == 0 and sim in (0, 1), (label, check_err, sim_err)
    return check
