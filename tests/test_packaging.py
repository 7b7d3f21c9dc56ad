"""The built wheel installs one top-level package, ``leadfollow``, and works on its own.

The wheel is built into a temporary directory and installed (``--no-deps``, not editable) into a
fresh virtualenv. The dependencies come from this (the development) environment through a ``.pth``
file holding its site-packages path: a plain path line, so Python does not run the development
environment's own ``.pth`` files and its editable ``leadfollow`` stays invisible (checked below).
From a temporary working directory that venv must import ``leadfollow`` from the wheel, find the
built-in scenarios, run ``leadfollow simulate``, and fail to import ``planner``, ``consensus`` and
``sim``: those names stay free for other distributions.
"""

from __future__ import annotations

import os
import re
import runpy
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PIP = (sys.executable, "-m", "pip")
SOURCE_PACKAGES = ("leadfollow", "planner", "consensus", "sim")


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folder_packages() -> set[str]:
    """Installed names of every folder with an ``__init__.py`` under the source packages."""
    out = set()
    for top in SOURCE_PACKAGES:
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            out.add(".".join(["leadfollow"] + ([] if top == "leadfollow" else [top]) + list(rel)))
    return out


def test_packages_list_covers_every_package_folder():
    """A new sub-package (folder with __init__.py) must be listed in pyproject, or it is lost."""
    listed = set(_setuptools()["packages"])
    missing = sorted(_folder_packages() - listed)
    assert not missing, f"add to [tool.setuptools] packages in pyproject.toml: {missing}"
    stale = sorted(listed - _folder_packages())
    assert not stale, f"listed in pyproject.toml but no such package folder: {stale}"


def test_package_dir_maps_the_source_folders():
    assert _setuptools()["package-dir"] == {
        "leadfollow": "leadfollow",
        "leadfollow.planner": "planner",
        "leadfollow.consensus": "consensus",
        "leadfollow.sim": "sim",
    }


# --------------------------------------------------------------------------- release files

VERSION_LINE = re.compile(r'^__version__ = "([^"]+)"$', re.M)


def _written_version() -> str:
    """The version as leadfollow/__init__.py writes it (the one place)."""
    (version,) = VERSION_LINE.findall((ROOT / "leadfollow" / "__init__.py").read_text("utf-8"))
    return version


def test_the_version_is_written_once_and_read_by_the_wheel_and_the_docs():
    from setuptools.config.pyprojecttoml import read_configuration

    import leadfollow

    version = _written_version()
    assert re.fullmatch(r"\d+\.\d+\.\d+((a|b|rc|\.dev)\d+)?", version), version
    assert leadfollow.__version__ == version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and project["dynamic"] == ["version"]
    # what setuptools writes into the wheel's metadata
    assert read_configuration(ROOT / "pyproject.toml")["project"]["version"] == version
    conf = runpy.run_path(str(ROOT / "docs" / "conf.py"))
    assert conf["version"] == conf["release"] == version
    assert version not in (ROOT / "docs" / "conf.py").read_text("utf-8")  # read, not copied


def test_citation_cff_parses_and_names_this_version():
    import yaml

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text("utf-8"))
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert str(cff["version"]) == _written_version()
    assert cff["license"] == "BSD-3-Clause"
    assert cff["message"] and cff["title"].startswith("leadfollow")
    assert all(a.get("name") or a.get("family-names") for a in cff["authors"])
    paper = cff["preferred-citation"]
    readme = (ROOT / "README.md").read_text("utf-8")
    assert paper["title"].replace("*", "\\*") in " ".join(readme.split())  # the seed paper
    assert paper["type"] and paper["authors"]


def test_licence_file_matches_the_metadata():
    text = (ROOT / "LICENSE").read_text("utf-8")
    assert text.startswith("BSD 3-Clause License\n")
    assert "Copyright (c) 2026, leadfollow developers" in text
    assert "Neither the name of the copyright holder" in text  # the third clause
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "BSD-3-Clause"


def test_changelog_has_unreleased_and_the_current_version():
    text = (ROOT / "CHANGELOG.md").read_text("utf-8")
    sections = re.findall(r"^## \[([^\]]+)\](?: - (\d{4}-\d{2}-\d{2}))?$", text, re.M)
    assert sections[0] == ("Unreleased", "")
    released = {name: date for name, date in sections[1:]}
    assert _written_version() in released and released[_written_version()]
    assert "Keep a Changelog" in text


# --------------------------------------------------------------------------- the built wheel


def _run(cmd: list[str], *, cwd: Path, env: dict[str, str] | None = None, timeout: float = 300):
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # Build from a copy: setuptools' build/ directory would otherwise keep (and ship) modules
    # deleted from the source tree, and the worktree stays untouched.
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for top in SOURCE_PACKAGES:
        shutil.copytree(ROOT / top, src / top, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    proc = _run(
        [*PIP, "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out), str(src)],
        cwd=src,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (built,) = out.glob("leadfollow-*.whl")
    return built


@pytest.fixture(scope="module")
def wheel_venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed and the dev environment's site-packages on a .pth."""
    home = tmp_path_factory.mktemp("venv") / "venv"
    venv.EnvBuilder(with_pip=False).create(home)
    python = home / "bin" / "python"
    proc = _run(
        [*PIP, "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        cwd=home,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    site = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            cwd=home,
        ).stdout.strip()
    )
    dev = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "leadfollow_dev_dependencies.pth").write_text("".join(f"{p}\n" for p in sorted(dev)))
    return home


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_wheel_top_level_and_contents(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        assert zf.read(top_level).decode().split() == ["leadfollow"]
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {
        "leadfollow"
    }
    # every module of every package folder (and nothing else), and the built-in scenarios
    expected = set()
    for top in SOURCE_PACKAGES:
        prefix = "leadfollow/" if top == "leadfollow" else f"leadfollow/{top}/"
        expected |= {
            prefix + p.relative_to(ROOT / top).as_posix() for p in (ROOT / top).rglob("*.py")
        }
    shipped = {n for n in names if n.endswith(".py")}
    assert sorted(expected - shipped) == [], "modules missing from the wheel"
    assert sorted(shipped - expected) == [], "modules in the wheel that are not in the source"
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    with zipfile.ZipFile(wheel) as zf:
        assert f"Version: {_written_version()}\n" in zf.read(metadata).decode()
    tomls = sorted(p.name for p in (ROOT / "sim" / "scenarios").glob("*.toml"))
    assert tomls and all(f"leadfollow/sim/scenarios/{t}" in names for t in tomls)
    for package in _folder_packages():
        assert package.replace(".", "/") + "/__init__.py" in names


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_wheel_venv_imports_leadfollow_from_the_wheel(wheel_venv, tmp_path):
    python = str(wheel_venv / "bin" / "python")
    code = (
        "import sys, leadfollow, numpy; "
        "print(leadfollow.__file__); print(numpy.__file__); print(leadfollow.__version__); "
        "print(any('__editable__' in type(f).__module__ for f in sys.meta_path))"
    )
    proc = _run([python, "-c", code], cwd=tmp_path, env=_env())
    assert proc.returncode == 0, proc.stderr
    lf_file, np_file, version, editable_finder = proc.stdout.split()
    assert Path(lf_file).is_relative_to(wheel_venv), lf_file  # the wheel, not the worktree
    assert not Path(lf_file).is_relative_to(ROOT)
    assert Path(np_file).is_relative_to(sysconfig.get_paths()["purelib"])  # deps: the dev env
    assert version == _project_version()
    assert editable_finder == "False"  # the dev env's editable finder .pth was not processed


def _project_version() -> str:
    return _written_version()


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
@pytest.mark.parametrize("name", ["planner", "consensus", "sim"])
def test_wheel_venv_leaves_generic_names_free(wheel_venv, tmp_path, name):
    proc = _run(
        [str(wheel_venv / "bin" / "python"), "-c", f"import {name}"], cwd=tmp_path, env=_env()
    )
    assert proc.returncode == 1
    assert f"No module named '{name}'" in proc.stderr


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_wheel_venv_cli_lists_and_simulates(wheel_venv, tmp_path):
    exe = str(wheel_venv / "bin" / "leadfollow")
    listing = _run([exe, "scenario", "list"], cwd=tmp_path, env=_env())
    assert listing.returncode == 0, listing.stderr
    listed = {line.split()[0] for line in listing.stdout.splitlines() if line.strip()}
    assert {p.stem for p in (ROOT / "sim" / "scenarios").glob("*.toml")} <= listed
    out = tmp_path / "run"
    run = _run(
        [exe, "simulate", "paper", "--no-figures", "--duration", "5", "--out", str(out)],
        cwd=tmp_path,
        env=_env(),
        timeout=600,  # every kernel compiled cold (a fresh venv has no numba cache): ~130 s
    )  # alone on the 2-core machine, up to twice that beside the suite's other worker
    assert run.returncode == 0, run.stdout + run.stderr
    assert (out / "summary.json").is_file() and (out / "results.npz").is_file()
