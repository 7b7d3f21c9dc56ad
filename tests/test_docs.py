"""The documentation site builds with zero warnings (what ``make docs`` runs, with warnings as
errors and nitpicky references), into a temporary directory and with notebook execution off
(the notebooks run in their own tests); the API pages cover ``leadfollow.__all__`` with their
numpydoc sections."""

from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import leadfollow

pytest.importorskip("sphinx", reason="the docs extra is not installed (pip install -e '.[docs]')")
pytest.importorskip("myst_nb", reason="the docs extra is not installed (pip install -e '.[docs]')")
pytest.importorskip("numpydoc", reason="the docs extra is not installed (pip install -e '.[docs]')")

pytestmark = pytest.mark.xdist_group("docs")

DOCS = Path(__file__).resolve().parents[1] / "docs"
PUBLIC = sorted(set(leadfollow.__all__) - {"__version__"})


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("docs")
    cmd = [
        sys.executable,
        "-m",
        "sphinx",
        "-W",
        "--keep-going",
        "-n",
        "-b",
        "html",
        "-D",
        "nb_execution_mode=off",
        "-d",
        str(out / "doctrees"),
        str(DOCS),
        str(out / "html"),
    ]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    return out / "html", log


def test_build_has_no_warnings(site):
    html, log = site
    assert not re.search(r"WARNING|ERROR", log), log[-4000:]
    for page in (
        "index",
        "getting-started",
        "scenarios",
        "method",
        "gallery",
        "notebooks/sni_gain_analysis",
        "notebooks/planner_benchmarking",
        "notebooks/index",
        "api/index",
        "api/subpackages",
    ):
        assert (html / f"{page}.html").is_file(), page
    assert (html / "_static" / "replay.png").read_bytes()[:4] == b"\x89PNG"


def test_api_pages_cover_the_public_api(site):
    html, _ = site
    index = (html / "api" / "index.html").read_text("utf-8")
    for name in PUBLIC:
        page = html / "api" / "generated" / f"leadfollow.{name}.html"
        assert page.is_file(), name
        assert f"leadfollow.{name}.html" in index, name
        text = page.read_text("utf-8")
        obj = getattr(leadfollow, name)
        if isinstance(obj, type):
            assert ("Attributes" in text or "Parameters" in text) and "Examples" in text, name
        else:
            sections = ["Returns", "Examples"]
            if inspect.signature(obj).parameters:
                sections.append("Parameters")
            for section in sections:
                assert section in text, (name, section)


def test_method_page_links_the_equations_to_functions(site):
    html, _ = site
    text = (html / "method.html").read_text("utf-8")
    for target in (
        "leadfollow.consensus.protocol.consensus_input",
        "leadfollow.consensus.protocol.follower_law",
        "leadfollow.consensus.protocol.leader_law",
        "leadfollow.consensus.protocol.closed_loop",
        "leadfollow.consensus.laws.consensus_error",
        "leadfollow.consensus.laws.pairwise_repulsion",
        "leadfollow.consensus.laws.obstacle_repulsion",
        "leadfollow.consensus.gain.k_star",
        "leadfollow.analyse",
    ):
        assert 'href="api/' in text and f"#{target}" in text, target
    assert "k^{*} = \\frac{\\mathrm{GM}}{\\lambda_{\\max}(H)}" in text  # the bound, as math


def _readme_equation_functions() -> set[str]:
    """The ``module.function`` names of the README's equation table (in leadfollow.consensus)."""
    readme = (DOCS.parent / "README.md").read_text("utf-8")
    table = readme.split("| paper | what | function |", 1)[1].split("\n\n", 1)[0]
    names = set()
    for row in table.splitlines():
        cells = row.split("|")
        if len(cells) > 3:
            names |= set(re.findall(r"`([a-z_]+\.[a-z_]+)`", cells[3]))
    return names


def test_method_page_and_readme_tables_agree(site):
    names = _readme_equation_functions()
    assert {"protocol.closed_loop", "gain.k_star", "laws.pairwise_repulsion"} <= names
    text = (site[0] / "method.html").read_text("utf-8")
    for name in sorted(names):
        assert f"#leadfollow.consensus.{name}" in text, name


def test_scenario_page_is_the_checked_reference(site):
    from leadfollow.sim.scenario import SCHEMA

    text = (site[0] / "scenarios.html").read_text("utf-8")
    for keys in SCHEMA.values():
        for key in keys:
            assert (
                f'<code class="docutils literal notranslate"><span class="pre">{key}</span>' in text
            ), key
