"""docker-compose.yml and the Dockerfile, checked by parsing (no Docker engine runs here)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.deploy.compose_file import interpolate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _environment(service: dict[str, Any]) -> dict[str, str]:
    env = service.get("environment", {})
    if isinstance(env, list):
        return dict(item.split("=", 1) for item in env)
    return {str(k): str(v) for k, v in env.items()}


RAY_SERVICES = {"ray-head", "ray-worker", "ray-dispatcher"}


def test_services_present(compose: dict[str, Any]) -> None:
    assert set(compose["services"]) == {"db", "api", "worker"} | RAY_SERVICES
    # The Ray services start only with `--profile ray`; the default stack is unchanged.
    for name, service in compose["services"].items():
        assert (service.get("profiles") == ["ray"]) == (name in RAY_SERVICES), name


def test_ray_profile_head_workers_and_dispatcher(compose: dict[str, Any]) -> None:
    services = compose["services"]
    head, node, dispatcher = (services[n] for n in ("ray-head", "ray-worker", "ray-dispatcher"))
    assert head["command"][:3] == ["ray", "start", "--head"]
    port = head["command"][head["command"].index("--port") + 1]
    assert head["command"][head["command"].index("--num-cpus") + 1] == "0"  # schedules only
    assert "--block" in head["command"] and "--block" in node["command"]
    address = f"ray-head:{port}"
    assert node["command"][node["command"].index("--address") + 1] == address
    assert dispatcher["command"][dispatcher["command"].index("--ray-address") + 1] == address
    assert "ray-head" in " ".join(head["healthcheck"]["test"])
    assert node["depends_on"]["ray-head"]["condition"] == "service_healthy"
    assert dispatcher["depends_on"]["ray-head"]["condition"] == "service_healthy"
    # --scale ray-worker=N: no fixed name or host port on the nodes.
    assert "container_name" not in node and "ports" not in node
    # One image (one Ray version) and the dispatcher's database and data volume everywhere.
    images = {services[n]["image"] for n in RAY_SERVICES} | {services["worker"]["image"]}
    assert len(images) == 1
    for service in (head, node, dispatcher):
        env = _environment(service)
        assert "@db:5432/" in env["EMPC_DATABASE_URL"] and env["EMPC_DATA_DIR"] == "/data"
        assert service["volumes"] == services["worker"]["volumes"]


def test_ray_start_commands_parse_with_the_installed_ray(compose: dict[str, Any]) -> None:
    from click.testing import CliRunner
    from ray.scripts.scripts import start

    for name in ("ray-head", "ray-worker"):
        arguments = ["2" if "${" in a else a for a in compose["services"][name]["command"][2:]]
        # --help after the arguments: click parses them all (unknown options fail), starts nothing.
        result = CliRunner().invoke(start, [*arguments, "--help"])
        assert result.exit_code == 0, (name, result.output)


def test_db_is_postgres_with_volume_and_healthcheck(compose: dict[str, Any]) -> None:
    db = compose["services"]["db"]
    assert db["image"].startswith("postgres:")
    assert any(v.split(":")[0] in compose["volumes"] for v in db["volumes"])
    test = db["healthcheck"]["test"]
    assert "pg_isready" in " ".join(test)


def test_api_runs_serve_without_embedded_workers(compose: dict[str, Any]) -> None:
    api = compose["services"]["api"]
    command = api["command"]
    assert command[:2] == ["empc", "serve"]
    assert command[command.index("--workers") + 1] == "0"
    assert api["depends_on"]["db"]["condition"] == "service_healthy"
    assert "healthz" in " ".join(api["healthcheck"]["test"])


def test_every_service_allows_the_api_by_service_name(compose: dict[str, Any]) -> None:
    """Other containers reach the API as http://api:8000; its Host check must answer that name.

    The interpolation leaves the variable's own extension (``EMPC_ALLOWED_HOSTS`` of the shell)."""
    from backend.settings import ServerSettings

    assert "api" in compose["services"]
    for name, service in compose["services"].items():
        if name == "db":
            continue
        raw = _environment(service)["EMPC_ALLOWED_HOSTS"]
        for shell, expected in (("", ["api"]), ("lab.example", ["api", "lab.example"])):
            value = interpolate(raw, {"EMPC_ALLOWED_HOSTS": shell} if shell else {})
            assert ServerSettings(allowed_hosts=value).allowed_hosts == expected, name


def test_worker_is_scalable_and_waits_for_healthy_services(compose: dict[str, Any]) -> None:
    worker = compose["services"]["worker"]
    assert worker["command"][:2] == ["empc", "worker"]
    # Scaling with --scale needs no fixed container name or host port.
    assert "container_name" not in worker and "ports" not in worker
    assert worker["depends_on"]["db"]["condition"] == "service_healthy"
    assert worker["depends_on"]["api"]["condition"] in {"service_healthy", "service_started"}


def test_api_and_worker_share_database_and_artifacts(compose: dict[str, Any]) -> None:
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    for service in (api, worker):
        env = _environment(service)
        assert env["EMPC_DATABASE_URL"].startswith("postgresql+psycopg://")
        assert "@db:5432/" in env["EMPC_DATABASE_URL"]
        assert env["EMPC_DATA_DIR"] == "/data"
    assert api["volumes"] == worker["volumes"]
    assert api["volumes"][0].split(":")[0] in compose["volumes"]
    assert api.get("image") == worker.get("image")


def test_every_service_command_is_a_real_cli_subcommand(compose: dict[str, Any]) -> None:
    from worker.cli.main import SUBCOMMANDS, build_parser

    for name in ("api", "worker", "ray-dispatcher"):
        command = compose["services"][name]["command"]
        assert command[0] == "empc" and command[1] in SUBCOMMANDS
        # The arguments parse with the real parser of that subcommand.
        parser = build_parser([command[1]])
        args = parser.parse_args(command[1:])
        assert args.command == command[1]


def test_dockerfile_is_slim_python_311_with_pinned_cpu_torch() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim", text, re.MULTILINE)
    assert "torch==2.13.0" in text
    cmd = re.search(r"^CMD (.+)$", text, re.MULTILINE)
    assert cmd is not None
    assert shlex.split(cmd.group(1).replace("[", "").replace("]", "").replace(",", ""))[:2] == [
        "empc",
        "serve",
    ]
