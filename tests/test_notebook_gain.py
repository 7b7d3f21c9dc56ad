"""Execute ``notebooks/sni_gain_analysis.ipynb`` with nbclient: every cell runs without error,
in the interpreter running the tests (the venv), and the walk-through reaches its conclusions."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "sni_gain_analysis.ipynb"

pytestmark = [pytest.mark.notebook, pytest.mark.slow, pytest.mark.xdist_group("notebook_gain")]


def _text(cell) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream":
            parts.append(out.get("text", ""))
        elif "data" in out and "text/plain" in out["data"]:
            parts.append(out["data"]["text/plain"])
    return "".join(parts)


@pytest.fixture(scope="module")
def executed():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    client.execute()  # timed by benchmarks/suite_timings.py
    return nb


def test_notebook_runs_without_errors(executed) -> None:
    errors = [
        o for c in executed.cells for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors


def test_notebook_kernel_is_the_test_interpreter(executed) -> None:
    out = _text(executed.cells[1])
    line = next(x for x in out.splitlines() if x.startswith("kernel python:"))
    kernel_python = line.split(":", 1)[1].strip()
    assert os.path.realpath(kernel_python) == os.path.realpath(sys.executable)
    assert Path(kernel_python).parent == Path(sys.executable).parent  # the venv's bin/


def test_notebook_conclusions(executed) -> None:
    nb = executed
    text = "\n".join(_text(c) for c in nb.cells if c.cell_type == "code")
    assert re.search(
        r"\(2s\^2\+s\+1\)/\(s\+1\)\^3 +not SNI +Im C\(jw\) touches zero at w = 1", text
    )
    assert re.search(r"paper C\(s\) +SNI ", text)
    assert "a sweep would say SNI" in text
    assert "growth per period: 1.30556" in text
    assert "matches switched_error_norms: True" in text
    assert "certificate feasible: True" in text
    assert "V strictly decreasing at every step: True" in text
    # section 6: the onsets through the product loop (leadfollow.delay_onset), within 5 %
    onsets = re.findall(r"simulated onset in \(\S+, \S+\] s \(([-+][0-9.]+)% of tau\*", text)
    assert len(onsets) == 4 and all(abs(float(p)) < 5 for p in onsets), onsets
    n_png = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert n_png >= 5  # SNI, gain figure, k* vs N and density, counterexample, certificate
