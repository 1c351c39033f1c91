"""docker/Dockerfile and docker/compose.yaml, checked as far as a machine without Docker can:
the Dockerfile parses into the expected instructions, and compose wires the service to PostgreSQL."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import yaml

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"


def instructions(path: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs: comments dropped, backslash continuations joined."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        full = (pending + line).strip()
        pending = ""
        word, _, rest = full.partition(" ")
        out.append((word.upper(), rest.strip()))
    assert not pending, "dangling line continuation"
    return out


def final_stage(steps: list[tuple[str, str]]) -> list[tuple[str, str]]:
    last_from = max(i for i, (word, _) in enumerate(steps) if word == "FROM")
    return steps[last_from:]


def test_dockerfile_runtime_image() -> None:
    steps = instructions(DOCKER / "Dockerfile")
    known = {"FROM", "RUN", "COPY", "ENV", "USER", "WORKDIR", "EXPOSE", "VOLUME", "HEALTHCHECK", "CMD", "ARG"}
    assert {word for word, _ in steps} <= known
    runtime = final_stage(steps)
    assert runtime[0][1].split()[0] == "python:3.11-slim"
    assert all(args.split()[0] == "python:3.11-slim" for word, args in steps if word == "FROM")
    # non-root: the last USER is set, is not root, and comes before CMD
    users = [(i, args) for i, (word, args) in enumerate(runtime) if word == "USER"]
    assert users, "the runtime stage must switch to a non-root user"
    user_index, user = users[-1]
    assert user.split(":")[0] not in ("root", "0")
    cmd_index = max(i for i, (word, _) in enumerate(runtime) if word == "CMD")
    assert user_index < cmd_index
    useradd = " ".join(args for word, args in runtime if word == "RUN")
    assert re.search(rf"useradd\b.*\b{re.escape(user)}\b", useradd)
    # health check on /livez
    health = [args for word, args in runtime if word == "HEALTHCHECK"]
    assert len(health) == 1 and "/livez" in health[0] and "CMD" in health[0]
    # starts the console script, and installs no training extra and no torch
    assert json.loads(runtime[cmd_index][1]) == ["packing-service"]
    text = (DOCKER / "Dockerfile").read_text()
    code = "\n".join(args for _, args in steps)
    assert "torch" not in code.lower()
    assert "[train" not in code and ".[" not in code
    installs = [args for word, args in steps if word == "RUN" and "pip" in args]
    assert installs and all("install -e" not in args for args in installs)
    assert "EXPOSE" in text and any(word == "EXPOSE" and "8000" in args for word, args in runtime)


def test_the_build_vendors_the_browser_assets_before_the_wheel() -> None:
    steps = instructions(DOCKER / "Dockerfile")
    build = steps[: max(i for i, (word, _) in enumerate(steps) if word == "FROM")]
    runs = [(i, args) for i, (word, args) in enumerate(build) if word == "RUN"]
    vendor = [i for i, args in runs if "service/static/vendor.sh" in args]
    wheel = [i for i, args in runs if "pip wheel" in args]
    npm = [i for i, args in runs if "install" in args and "npm" in args.split()]
    assert vendor and wheel and npm and npm[0] < vendor[0] < wheel[0]
    # the runtime stage gets the files inside the wheel (package data), and no npm
    assert not any("npm" in args for word, args in final_stage(steps) if word == "RUN")
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert '"static/vendor/**/*"' in pyproject
    ignored = (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
    assert "service/static/vendor" in ignored


def test_dockerignore_keeps_the_context_small() -> None:
    lines = (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
    assert "**" in lines and "!service/**" in lines
    assert not any(line.startswith("!.venv") for line in lines)


def _env(service: dict[str, Any]) -> dict[str, str]:
    env = service.get("environment", {})
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {str(k): str(v) for k, v in env.items()}


def test_compose_service_and_postgres_are_wired() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) >= {"service", "postgres"}
    app, db = services["service"], services["postgres"]
    assert app["build"]["dockerfile"] == "docker/Dockerfile"
    assert (DOCKER / app["build"]["context"] / app["build"]["dockerfile"]).resolve() == DOCKER / "Dockerfile"
    url = urlsplit(_env(app)["PACKING_DATABASE_URL"])
    db_env = _env(db)
    assert url.scheme == "postgresql"
    assert url.hostname == "postgres" and (url.port or 5432) == 5432
    assert url.username == db_env["POSTGRES_USER"] and url.password == db_env["POSTGRES_PASSWORD"]
    assert url.path.lstrip("/") == db_env["POSTGRES_DB"]
    assert db["image"].startswith("postgres:")
    assert app["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    assert "PACKING_API_KEYS" in _env(app)
    assert any(str(p).endswith(":8000") for p in app["ports"])
