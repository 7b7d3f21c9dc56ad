"""Sweeps that survive their cluster (issue 22), on a real ``distributed.LocalCluster`` of
process workers hosted by a child process (tests/_dask_faults.py): a killed worker, a closed
scheduler, a SIGKILLed client, and a journal written by the older version with
``error: "None"`` rows. Every run must be recorded exactly once and equal a local sweep's
(except ``wall_seconds``); ``--json`` prints only JSON on stdout and at most one line on stderr.

Each scenario is bounded (every step at most ``BOUND`` s; a hung sweep is killed and fails the
test). The same scenarios, and the SIGKILL of the whole cluster at every point of a sweep, run
20 times in a row in benchmarks/sweep_faults.py.
"""

from __future__ import annotations

import json

import _dask_faults as faults
import pytest
from leadfollow.sim.sweep.journal import is_lost, read_journal, repair_journal

pytestmark = pytest.mark.xdist_group("sweep-faults")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The fault sweep on the local pool: its directory and its rows."""
    pytest.importorskip("distributed", reason="dask.distributed not installed (leadfollow[dask])")
    out = tmp_path_factory.mktemp("reference") / "local"
    return out, faults.local_rows(out)


@pytest.fixture(autouse=True)
def _no_leftovers():
    yield
    faults.cleanup()


def _ok(outcome):
    assert outcome.ok, outcome.what
    return outcome.details


@pytest.mark.slow
def test_worker_killed(reference, tmp_path):
    _ok(faults.worker_kill(tmp_path, reference[1]))


@pytest.mark.slow
def test_scheduler_closed(reference, tmp_path):
    details = _ok(faults.scheduler_close(tmp_path, reference[1], after=2))
    assert details["aborted"] and details["rows_before"] < faults.N_RUNS


@pytest.mark.slow
def test_client_killed(reference, tmp_path):
    _ok(faults.client_kill(tmp_path, reference[1]))


@pytest.mark.slow
def test_old_journal_with_none_rows(reference, tmp_path):
    details = _ok(faults.none_journal(tmp_path, reference[1], reference[0]))
    assert details["fake_rows"] >= 2


LOST = [
    ("None", True),
    ("CancelledError", True),
    ("FutureCancelledError: run_task-1 cancelled for reason: scheduler-connection-lost", True),
    ("CommClosedError: in <TCP (closed)>: Stream is closed", True),
    ("ClosedClientError: Client is closed. Can't send update-graph message.", True),
    ("ConnectionResetError: [Errno 104] Connection reset by peer", True),
    ("SimulationError: an agent jumped 12 m in one step", False),
    ("PlanningError: rrtstar found no path", False),
    ("ValueError: None of the above", False),
    (None, False),
    ("", False),
]


@pytest.mark.parametrize(("error", "lost"), LOST)
def test_is_lost(error, lost):
    assert is_lost(error) is lost


def test_repair_drops_lost_rows(tmp_path):
    """The journal keeps real rows (failed ones too) in order, drops the fake ones and a cut
    last line; read_journal then sees each run once."""
    recs = [
        {"run_id": "a", "error": None},
        {"run_id": "b", "error": "None"},
        {"run_id": "c", "error": "SimulationError: an agent jumped"},
        {"run_id": "d", "error": "CommClosedError: Stream is closed"},
        {"run_id": "b", "error": None},
    ]
    path = tmp_path / "runs.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"run_id": "e", "err')
    assert [r["run_id"] for r in read_journal(tmp_path)] == ["a", "c", "b"]
    assert repair_journal(path) == 2
    kept = [json.loads(line) for line in path.read_text().splitlines()]
    assert kept == [recs[0], recs[2], recs[4]]
    assert repair_journal(path) == 0 and path.read_text().endswith("\n")
