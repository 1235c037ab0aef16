"""A wheel built from the source tree, installed in a fresh venv, migrates a database.

This is the install a lab gets from ``pip install .`` (not ``-e``): nothing of the
repository is beside the package, so the wheel must carry what valverig reads from its own
directory (the Alembic migrations, ``bus/rig.dbc``). The core install leaves out the
``postgres`` and ``dask`` extras, and asking for either names the extra to install.

Needs the package registry (the wheel's build backend and its dependencies are installed
from it; pip's cache makes a rerun quicker): CI has it, and the test is never skipped.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from valverig.db import migrate

# one xdist worker builds the wheel once for the whole module (loadgroup)
pytestmark = [pytest.mark.registry, pytest.mark.timeout(1200), pytest.mark.xdist_group("wheel")]

ROOT = Path(__file__).resolve().parents[2]
# what setuptools reads to build the wheel; the rest of the checkout stays out of its way
SOURCES = ("pyproject.toml", "README.md", "backend")
PIP_TIMEOUT_S = 900.0
RUN_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class Install:
    wheel: Path
    bin: Path
    workdir: Path  # a directory outside the repository, where the commands run


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment of a fresh shell: no PYTHONPATH (it would import the checkout's
    valverig instead of the installed one), no outer venv, no VALVERIG_* of the test run."""
    env = {k: v for k, v in os.environ.items()
           if k not in {"PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP"}
           and not k.startswith("VALVERIG_")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return {**env, **extra}


def _run(args: list[str | Path], *, cwd: Path, timeout_s: float = RUN_TIMEOUT_S,
         **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=_clean_env(**env),
                          capture_output=True, text=True, timeout=timeout_s, check=False)


def _check(r: subprocess.CompletedProcess[str]) -> None:
    assert r.returncode == 0, (
        f"{r.args}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Install:
    tmp = tmp_path_factory.mktemp("wheel")
    # a copy of the sources: setuptools builds in build/ and *.egg-info beside them, and a
    # stale build/ of the checkout would put files into the wheel that git no longer has
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns(
                "__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info", "build"))
        else:
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    _check(_run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", dist,
                 src], cwd=tmp, timeout_s=PIP_TIMEOUT_S))
    wheels = sorted(dist.glob("valverig-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp / "venv"
    _check(_run([sys.executable, "-m", "venv", venv], cwd=tmp))
    bin_dir = venv / "bin"
    # the core install only: no extras, its dependencies from the registry
    # --no-compile: the commands below byte-compile only the modules they import
    _check(_run([bin_dir / "python", "-m", "pip", "install", "--quiet", "--no-compile",
                 wheels[0]], cwd=tmp, timeout_s=PIP_TIMEOUT_S))
    workdir = tmp / "elsewhere"
    workdir.mkdir()
    return Install(wheels[0], bin_dir, workdir)


def test_the_wheel_carries_what_the_package_reads_at_run_time(install):
    names = set(zipfile.ZipFile(install.wheel).namelist())
    versions = sorted(p.name for p in migrate.MIGRATIONS_DIR.glob("versions/*.py"))
    assert versions, migrate.MIGRATIONS_DIR
    for name in ["env.py", "script.py.mako", *(f"versions/{v}" for v in versions)]:
        assert f"valverig/migrations/{name}" in names, name
    assert "valverig/bus/rig.dbc" in names
    assert "valverig/py.typed" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith((".nbi", ".nbc"))]


def test_the_installed_package_is_the_wheel_not_the_checkout(install):
    r = _run([install.bin / "python", "-c", "import valverig; print(valverig.__file__)"],
             cwd=install.workdir)
    _check(r)
    where = Path(r.stdout.strip()).resolve()
    assert where.is_relative_to(install.bin.parent.resolve()), where
    assert not where.is_relative_to(ROOT), where


def test_valverig_help_lists_the_commands(install):
    r = _run([install.bin / "valverig", "--help"], cwd=install.workdir)
    _check(r)
    for command in ("serve", "worker", "db"):
        assert command in r.stdout, r.stdout


def test_db_upgrade_from_the_wheel_brings_a_fresh_sqlite_file_to_head(install, tmp_path):
    db = tmp_path / "lab.db"
    r = _run([install.bin / "valverig", "db", "upgrade"], cwd=install.workdir,
             VALVERIG_DATABASE_URL=f"sqlite:///{db}")
    _check(r)
    head = migrate.head_revision()  # of the sources the wheel was built from
    assert f"schema revision {head}" in r.stdout, r.stdout
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT version_num FROM alembic_version").fetchall() == [(head,)]
        tables = {row[0] for row in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"profiles", "devices", "jobs", "rigs", "runs"} <= tables, tables


def test_postgresql_without_its_extra_names_the_extra(install):
    r = _run([install.bin / "python", "-c", "import psycopg"], cwd=install.workdir)
    assert r.returncode != 0, "psycopg is in the core install; it belongs to the postgres extra"
    r = _run([install.bin / "valverig", "db", "upgrade"], cwd=install.workdir,
             VALVERIG_DATABASE_URL="postgresql+psycopg://nobody@127.0.0.1:9/none")
    assert r.returncode == 2, r.stderr
    assert "pip install 'valverig[postgres]'" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr


def test_a_dask_scheduler_without_its_extra_names_the_extra(install):
    r = _run([install.bin / "python", "-c", "import distributed"], cwd=install.workdir)
    assert r.returncode != 0, "distributed is in the core install; it belongs to the dask extra"
    # the executor itself, not `valverig worker --campaigns`: that imports (and compiles)
    # the simulation first, half a minute here, for the same two lines; the CLI's one-line
    # form of the error is tests/test_extras.py's. The address is never dialled.
    probe = (
        "from valverig.extras import MissingExtraError\n"
        "from valverig.worker.executors import make_executor\n"
        "try:\n"
        "    make_executor('tcp://127.0.0.1:9')\n"
        "except MissingExtraError as err:\n"
        "    print(err)\n"
        "else:\n"
        "    raise SystemExit('a Dask executor without distributed')\n")
    r = _run([install.bin / "python", "-c", probe], cwd=install.workdir)
    _check(r)
    assert "pip install 'valverig[dask]'" in r.stdout, r.stdout
