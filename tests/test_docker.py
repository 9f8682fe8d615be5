"""docker/: what can be checked without a Docker engine, checked.

No Docker engine, compose plugin or netem runs here. So: the compose file is validated
against the compose specification's JSON schema (the one the ``docker-compose==1.29.2``
wheel ships as ``compose/config/compose_spec.json``, fetched with ``pip download`` into a
temporary directory; skipped with the reason if the registry cannot be reached), every
service command is parsed by the real ``telemap`` parser, the Dockerfile copies every
package folder, its install steps (``docker/install.sh``) run in a fresh venv on a copy of
exactly what the Dockerfile copies, and ``docker/netem.sh`` refuses bad values.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest

from telemap.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
COMPOSE_WHEEL = "docker-compose==1.29.2"
SCHEMA_IN_WHEEL = "compose/config/compose_spec.json"

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _compose() -> Any:
    import yaml

    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def _expand(arg: str) -> str:
    """``${VAR:-default}`` as compose expands it with ``VAR`` unset."""
    return re.sub(r"\$\{[A-Z0-9_]+:-([^}]*)\}", lambda m: m.group(1), arg)


@pytest.fixture(scope="module")
def compose_schema(tmp_path_factory: pytest.TempPathFactory) -> Any:
    dest = tmp_path_factory.mktemp("compose-wheel")
    got = subprocess.run(
        [sys.executable, "-m", "pip", "download", "-q", "--no-deps", COMPOSE_WHEEL,
         "-d", str(dest)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    wheels = list(dest.glob("docker_compose-*.whl"))
    if got.returncode != 0 or not wheels:
        pytest.skip(f"cannot download {COMPOSE_WHEEL} (registry unreachable?): {got.stderr[-200:]}")
    with zipfile.ZipFile(wheels[0]) as z:
        return json.loads(z.read(SCHEMA_IN_WHEEL))


def test_the_compose_file_is_valid_against_the_compose_schema(compose_schema: Any) -> None:
    import jsonschema

    assert compose_schema["$schema"].startswith("http://json-schema.org/draft/2019-09/")
    errors = [
        f"{'/'.join(map(str, e.path))}: {e.message}"
        for e in jsonschema.Draft201909Validator(compose_schema).iter_errors(_compose())
    ]
    assert errors == []


def test_the_sites_are_clients_of_the_router_on_networks_of_their_own() -> None:
    services = _compose()["services"]
    assert set(services) == {"router", "local", "remote"}
    assert set(services["router"]["networks"]) == {"local-net", "remote-net"}
    for site in ("local", "remote"):
        s = services[site]
        assert s["networks"] == [f"{site}-net"]
        assert "--mode=client" in s["command"]
        assert "--connect=tcp/router:7447" in s["command"]
        assert "runs:/runs" in s["volumes"]
        assert s["depends_on"]["router"]["condition"] == "service_healthy"


@pytest.mark.parametrize("service", ["router", "local", "remote"])
def test_compose_commands_parse_with_the_real_command_line(service: str) -> None:
    argv = [_expand(str(a)) for a in _compose()["services"][service]["command"]]
    args = build_parser(argv).parse_args(argv)
    assert args.command == service
    if service != "router":
        from telemap.core.site_args import options_from_args
        from telemap.protocol import injection_config_from_args, session_config_from_args

        opts = options_from_args(args, service)  # every value valid, as the site checks it
        assert session_config_from_args(args).mode == "client"
        injection_config_from_args(args)
        assert str(opts.run_dir).startswith("/runs/")


def _copied_paths() -> list[str]:
    """The sources of the Dockerfile's COPY lines."""
    paths: list[str] = []
    for line in (DOCKER / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            paths += line.split()[1:-1]
    return paths


def test_the_image_copies_every_package_of_the_distribution() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    folders = set(pyproject["tool"]["setuptools"]["package-dir"].values())
    copied = set(_copied_paths())
    assert {f.split("/")[0] for f in folders} <= copied
    dockerfile = (DOCKER / "Dockerfile").read_text()
    assert "USER telemap" in dockerfile
    assert "HEALTHCHECK" in dockerfile
    assert "docker/install.sh" in dockerfile


def test_the_healthcheck_says_unhealthy_without_a_router() -> None:
    out = subprocess.run(
        [sys.executable, str(DOCKER / "healthcheck.py")],
        capture_output=True, text=True, env={"TELEMAP_ROUTER_PORT": "1"},
    )  # fmt: skip
    assert out.returncode == 1, out.stdout + out.stderr  # PID 1 here is no telemap process
    assert "telemap healthcheck:" in out.stdout


@pytest.mark.parametrize(
    "args", [["eth0", "fast"], ["eth0", "20ms", "lots"], ["eth0", "20ms", "1ms", "two"], ["eth0"]]
)
def test_netem_script_refuses_bad_values_with_exit_2(args: list[str]) -> None:
    out = subprocess.run(["sh", str(DOCKER / "netem.sh"), *args], capture_output=True, text=True)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_image_install_steps_run_in_a_fresh_venv(tmp_path: Path) -> None:
    """``docker/install.sh`` on a copy of what the Dockerfile copies, in a new venv."""
    context = tmp_path / "context"
    context.mkdir()
    for path in _copied_paths():
        src = ROOT / path
        dst = context / path
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
        else:
            shutil.copy2(src, dst)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    env = {"PATH": "/usr/bin:/bin", "PIP": str(venv / "bin" / "pip"),
           "PYTHON": str(venv / "bin" / "python")}  # fmt: skip
    out = subprocess.run(
        ["sh", str(context / "docker" / "install.sh"), str(context)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    if out.returncode != 0 and "Could not find a version" in out.stderr + out.stdout:
        pytest.skip("the package registry is unreachable")
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert "telemap: C law built" in out.stdout
