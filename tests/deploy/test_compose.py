"""docker-compose.yml: valid against the Compose Specification's JSON schema (shipped in
tests/data, no Docker engine needed), and the lab it describes: PostgreSQL with a named
volume, a one-shot migration everything waits for, the service without embedded workers,
one real-time simulated worker per rig, the compute worker; every valverig command in it is
one the CLI accepts."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from helpers.compose import ROOT, command_of, env_of, load_compose

SPEC = Path(__file__).resolve().parents[1] / "data" / "compose-spec.json"
VALVERIG_SERVICES = ("migrate", "service", "worker-sim-1", "worker-sim-2", "worker-campaigns")
REQUIRED_ENV = ("VALVERIG_DATABASE_URL", "VALVERIG_SECRET_KEY", "VALVERIG_ADMIN_PASSWORD")


def compose_errors(doc: dict[str, Any]) -> list[str]:
    schema = json.loads(SPEC.read_text())
    # the file names draft 2019-09 as "http://json-schema.org/draft/2019-09/schema#", which
    # jsonschema does not recognise by that spelling: name the draft explicitly
    assert "2019-09" in schema["$schema"]
    validator = jsonschema.Draft201909Validator
    validator.check_schema(schema)
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
            for e in validator(schema).iter_errors(doc)]


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return load_compose()


def test_the_compose_file_follows_the_compose_specification(compose):
    assert compose_errors(compose) == []


def test_the_schema_check_catches_mistakes(compose):
    bad = copy.deepcopy(compose)
    bad["services"]["service"]["healthcheck"]["intervall"] = "10s"
    bad["services"]["migrate"]["depends_on"]["postgres"]["condition"] = "service_done"
    bad["services"]["worker-sim-1"]["ports"] = [{"target": "eighty"}]
    errors = compose_errors(bad)
    assert len(errors) >= 3, errors
    assert any("intervall" in e for e in errors)


def test_the_lab_has_its_services_with_health_checks_and_a_named_volume(compose):
    services = compose["services"]
    assert set(services) == {"postgres", *VALVERIG_SERVICES}
    pg = services["postgres"]
    assert pg["image"].startswith("postgres:")
    assert "pgdata:/var/lib/postgresql/data" in pg["volumes"]
    assert "pgdata" in compose["volumes"]
    assert "pg_isready" in " ".join(pg["healthcheck"]["test"])
    health = " ".join(services["service"]["healthcheck"]["test"])
    assert "/api/v1/health" in health
    assert services["service"]["ports"] == ["${VALVERIG_PORT:-8000}:8000"]
    for name in VALVERIG_SERVICES:
        s = services[name]
        assert s["build"]["context"] == "." and (ROOT / s["build"]["dockerfile"]).is_file()
        env = env_of(s)
        for var in REQUIRED_ENV:
            assert env.get(var), (name, var)
        assert "@postgres:5432/" in env["VALVERIG_DATABASE_URL"], name
        assert env["VALVERIG_DATABASE_URL"].startswith("postgresql+psycopg://")


def test_everything_waits_for_one_migration(compose):
    services = compose["services"]
    assert command_of(services["migrate"]) == ["db", "upgrade"]
    assert services["migrate"]["depends_on"] == {"postgres": {"condition": "service_healthy"}}
    assert services["migrate"]["restart"] == "no"
    for name in VALVERIG_SERVICES[1:]:
        dep = services[name]["depends_on"]
        assert dep["migrate"] == {"condition": "service_completed_successfully"}, name
        if name != "service":  # workers start once the service answers its health check
            assert dep["service"] == {"condition": "service_healthy"}, name
    # nothing but `migrate` upgrades: the service's own upgrade then finds the head
    others = [command_of(services[n]) for n in VALVERIG_SERVICES[1:]]
    assert not any(c[:2] == ["db", "upgrade"] for c in others)


def test_the_commands_are_the_lab_roles(compose):
    services = compose["services"]
    serve = command_of(services["service"])
    assert serve[0] == "serve" and "--no-worker" in serve
    assert serve[serve.index("--host") + 1] == "0.0.0.0"
    for rig in ("sim-1", "sim-2"):
        cmd = command_of(services[f"worker-{rig}"])
        assert cmd == ["worker", "--rig", rig, "--simulated", "--realtime"]
    assert command_of(services["worker-campaigns"]) == ["worker", "--campaigns"]
    # a normal service now (no compose profile), restarted like the rig workers
    assert "profiles" not in services["worker-campaigns"]
    assert services["worker-campaigns"]["restart"] == "unless-stopped"
    assert "VALVERIG_DASK_SCHEDULER" in env_of(services["worker-campaigns"])


@pytest.mark.parametrize("name", VALVERIG_SERVICES)
def test_every_command_is_one_the_cli_accepts(compose, name):
    import click
    import typer

    from valverig.cli import app

    group = typer.main.get_command(app)
    args = command_of(compose["services"][name])
    with group.make_context("valverig", list(args), resilient_parsing=False) as ctx:
        cmd_name, cmd, rest = group.resolve_command(ctx, list(args))
        assert cmd is not None, args
        if isinstance(cmd, click.Group):  # `db upgrade`
            sub_ctx = cmd.make_context(cmd_name or "", list(rest), parent=ctx)
            _, cmd, rest = cmd.resolve_command(sub_ctx, list(rest))
            assert cmd is not None
            cmd.make_context(cmd.name or "", list(rest), parent=sub_ctx)
        else:
            cmd.make_context(cmd_name or "", list(rest), parent=ctx)


def test_the_dockerfile_builds_what_the_compose_file_runs():
    text = (ROOT / "Dockerfile").read_text()
    assert re.search(r'^ENTRYPOINT \["valverig"\]', text, re.M)
    for src in re.findall(r"^COPY (?!--from)(\S+(?: \S+)*) \S+$", text, re.M):
        for part in src.split():
            assert (ROOT / part).exists(), part
    # editable: frontend/ is found beside backend/; the compose file's lab runs on
    # PostgreSQL, so the image has the extra that drives it
    assert re.search(r"pip install -e '\.\[[^]]*postgres[^]]*\]'", text)
    assert "postgresql-client" in text  # pg_dump for `valverig db backup`
