"""The optional extras (postgres, dask): a missing one is one sentence naming the extra.

The test venv has both installed; hiding the module (None in sys.modules makes its import
fail as a missing module does) shows what a core install without the extra sees.
tests/commands/test_wheel.py checks the same on a real install without them.
"""

from __future__ import annotations

import sys

import pytest
from typer.testing import CliRunner

from valverig import extras
from valverig.db.session import make_engine
from valverig.worker.executors import make_executor

PG_URL = "postgresql+psycopg://nobody@127.0.0.1:9/none"


@pytest.fixture()
def no_psycopg(monkeypatch):
    monkeypatch.setitem(sys.modules, "psycopg", None)


@pytest.fixture()
def no_distributed(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)


def test_a_postgresql_engine_without_psycopg_names_the_extra(no_psycopg):
    with pytest.raises(extras.MissingExtraError, match=r"pip install 'valverig\[postgres\]'"):
        make_engine(PG_URL)


def test_sqlite_needs_no_extra(no_psycopg, tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'core.db'}")
    with engine.connect():
        pass
    engine.dispose()


def test_a_dask_executor_without_distributed_names_the_extra(no_distributed):
    with pytest.raises(extras.MissingExtraError, match=r"pip install 'valverig\[dask\]'"):
        make_executor("tcp://127.0.0.1:9")
    assert make_executor(None, threads=1).name == "local"  # the local one needs nothing


def test_a_failing_import_inside_an_installed_extra_is_not_hidden(monkeypatch):
    """Only the extra's own module missing is 'not installed'; a broken install of it (one
    of its own imports failing) keeps its real error."""
    broken = ModuleNotFoundError("No module named 'psycopg_c'", name="psycopg_c")
    assert not extras.is_missing(broken, extras.POSTGRES)
    assert extras.is_missing(ModuleNotFoundError("x", name="psycopg"), extras.POSTGRES)
    assert not extras.is_missing(ImportError("x", name="psycopg"), extras.POSTGRES)

    def fail(_name):
        raise broken

    monkeypatch.setattr(extras.importlib, "import_module", fail)
    with pytest.raises(ModuleNotFoundError) as err:
        extras.require(extras.POSTGRES)
    assert err.value is broken


def test_the_cli_says_it_in_one_line(no_psycopg, monkeypatch):
    from valverig.cli import app
    from valverig.config import get_settings

    monkeypatch.setenv("VALVERIG_DATABASE_URL", PG_URL)
    get_settings.cache_clear()
    try:
        r = CliRunner().invoke(app, ["db", "upgrade"])
    finally:
        get_settings.cache_clear()
    assert r.exit_code == 2, r.output
    assert "valverig: a PostgreSQL database" in r.output
    assert "pip install 'valverig[postgres]'" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
