"""``valverig user add``, ``valverig token create|revoke`` and the first admin of ``serve``."""

from __future__ import annotations

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from valverig.cli import app as cli
from valverig.config import Settings, get_settings
from valverig.db import accounts
from valverig.db.models import AuditEntry, User, utcnow
from valverig.db.session import make_engine, make_sessionmaker


@pytest.fixture()
def db_url(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'accounts.db'}"
    monkeypatch.setenv("VALVERIG_DATABASE_URL", url)
    get_settings.cache_clear()
    yield url
    get_settings.cache_clear()


def _factory(url: str):
    return make_sessionmaker(make_engine(url))


def test_user_add_token_create_and_revoke(db_url):
    runner = CliRunner()
    r = runner.invoke(cli, ["user", "add", "bob", "--role", "technician", "--password-stdin"],
                      input="a good password\n")
    assert r.exit_code == 0, r.output
    assert "created user 'bob' (technician)" in r.stdout
    r = runner.invoke(cli, ["user", "add", "amy", "--role", "viewer"],
                      input="another password\nanother password\n")
    assert r.exit_code == 0, r.output
    assert "another password" not in r.stdout
    dup = runner.invoke(cli, ["user", "add", "bob", "--role", "viewer", "--password-stdin"],
                        input="a good password\n")
    assert dup.exit_code == 2 and "exists" in dup.stderr
    bad = runner.invoke(cli, ["user", "add", "x", "--role", "root", "--password-stdin"],
                        input="a good password\n")
    assert bad.exit_code == 2

    r = runner.invoke(cli, ["token", "create", "--user", "bob", "--name", "ci",
                            "--expires-days", "7"])
    assert r.exit_code == 0, r.output
    token = r.stdout.strip().splitlines()[-1]
    assert token.startswith("vr_") and "shown once" in r.stderr
    factory = _factory(db_url)
    with factory() as s:
        found = accounts.principal_for_token(s, token, now=utcnow())
        assert found is not None and found[0].name == "bob" and found[0].role == "technician"
        token_id = found[0].token_id
        assert s.scalar(select(User.password_hash).where(User.name == "bob")) != \
            "a good password"
    r = runner.invoke(cli, ["token", "revoke", str(token_id)])
    assert r.exit_code == 0 and "revoked" in r.stdout
    with factory() as s:
        assert accounts.principal_for_token(s, token, now=utcnow()) is None
        actions = [e.action for e in s.scalars(select(AuditEntry).order_by(AuditEntry.id))]
        actors = {e.actor for e in s.scalars(select(AuditEntry))}
    assert actions == ["create_user", "create_user", "create_token", "revoke_token"]
    assert all(a.startswith("cli:") for a in actors)
    assert runner.invoke(cli, ["token", "revoke", "987654"]).exit_code == 2
    assert "bob\ttechnician" in runner.invoke(cli, ["user", "list"]).stdout


def test_first_start_prints_a_generated_admin_password_once(db_url, capsys):
    from valverig.commands.accounts import create_first_admin
    from valverig.commands.service import prepare_database

    settings = Settings(database_url=db_url)
    prepare_database(settings, seed=False)
    create_first_admin(settings)
    out = capsys.readouterr().out
    assert "'admin'" in out and "shown only this once" in out
    password = out.split("once:")[1].split()[0]
    uid = accounts.sign_in(_factory(db_url), username="admin", password=password,
                           address="127.0.0.1", now=utcnow())
    assert uid == 1
    create_first_admin(settings)
    assert capsys.readouterr().out == ""


def test_first_start_uses_the_admin_password_setting(db_url, capsys):
    from valverig.commands.accounts import create_first_admin
    from valverig.commands.service import prepare_database

    settings = Settings(database_url=db_url, admin_password="from the environment")
    prepare_database(settings, seed=False)
    create_first_admin(settings)
    out = capsys.readouterr().out
    assert "VALVERIG_ADMIN_PASSWORD" in out and "from the environment" not in out
    assert accounts.sign_in(_factory(db_url), username="admin",
                            password="from the environment", address="::1", now=utcnow()) == 1


def test_token_commands_refuse_bad_input_in_one_line(db_url):
    runner = CliRunner()
    assert runner.invoke(cli, ["user", "add", "dee", "--role", "viewer", "--password-stdin"],
                         input="a good password\n").exit_code == 0
    for args in (["token", "revoke", "99999999999999999999"],
                 ["token", "revoke", "0"],
                 ["token", "create", "--user", "dee", "--name", " "],
                 ["token", "create", "--user", "nobody", "--name", "x"],
                 ["token", "create", "--user", "dee", "--name", "x", "--role", "admin"]):
        r = runner.invoke(cli, args)
        assert r.exit_code == 2, (args, r.output)
        assert len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
        assert "Traceback" not in r.output
    with _factory(db_url).begin() as s:
        s.execute(User.__table__.update().where(User.name == "dee").values(disabled=True))
    r = runner.invoke(cli, ["token", "create", "--user", "dee", "--name", "x"])
    assert r.exit_code == 2 and "disabled" in r.stderr


def test_a_bad_admin_password_setting_is_one_line(db_url, capsys):
    import typer

    from valverig.commands.accounts import create_first_admin
    from valverig.commands.service import prepare_database

    settings = Settings(database_url=db_url, admin_password="short")
    prepare_database(settings, seed=False)
    with pytest.raises(typer.Exit) as exc:
        create_first_admin(settings)
    assert exc.value.exit_code == 2
    err = capsys.readouterr().err
    assert "VALVERIG_ADMIN_PASSWORD" in err and "8 characters" in err
    with _factory(db_url)() as s:
        assert s.scalar(select(User.id)) is None
    # an empty value is no password: one is generated
    blank = Settings(database_url=db_url, admin_password="")
    assert blank.admin_password is None
    create_first_admin(blank)
    assert "shown only this once" in capsys.readouterr().out


def test_bad_settings_and_bad_options_are_one_line(db_url, monkeypatch):
    runner = CliRunner()
    for var, value, expected in (("VALVERIG_CORS_ORIGINS", "*", "VALVERIG_CORS_ORIGINS"),
                                 ("VALVERIG_CONTROL_RATE_HZ", "abc",
                                  "VALVERIG_CONTROL_RATE_HZ")):
        monkeypatch.setenv(var, value)
        get_settings.cache_clear()
        r = runner.invoke(cli, ["user", "list"])
        assert r.exit_code == 2, r.output
        assert r.stderr.strip().splitlines() == [r.stderr.strip()] and expected in r.stderr
        monkeypatch.delenv(var)
    get_settings.cache_clear()
    r = runner.invoke(cli, ["simulate", "--cycles", "0"])
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "--cycles" in r.stderr and "╭" not in r.stderr


def test_serve_refuses_an_all_interfaces_bind_without_a_secret(db_url, monkeypatch):
    from valverig.config import is_loopback

    monkeypatch.delenv("VALVERIG_SECRET_KEY", raising=False)
    get_settings.cache_clear()
    assert not is_loopback("") and not is_loopback("0.0.0.0") and is_loopback("::1")
    for host in ("", "0.0.0.0"):
        r = CliRunner().invoke(cli, ["serve", "--host", host, "--no-worker"])
        assert r.exit_code == 2 and "VALVERIG_SECRET_KEY" in r.stderr
