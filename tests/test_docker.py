"""docker/: the image ships every package, and the compose commands parse with the real CLI.

No Docker engine runs here, so the files are checked for what can break silently: a
package missing from the image, or a compose command using an option that does not exist.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from telemap.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _compose_commands() -> dict[str, list[str]]:
    """The ``command:`` lists of the compose services, with ${VAR:-default} expanded."""
    commands: dict[str, list[str]] = {}
    service = None
    in_services = in_command = False
    for raw in (ROOT / "docker" / "compose.yaml").read_text().splitlines():
        line = raw.split(" #")[0].rstrip()
        if line.startswith("services:"):
            in_services = True
            continue
        if not in_services or not line.strip():
            continue
        m = re.match(r"^  ([a-z_-]+):$", line)
        if m:
            service, in_command = m.group(1), False
            continue
        if re.match(r"^    command:\s*\[", line):
            items = re.findall(r'"([^"]*)"', line)
            commands[service or "?"] = items
            in_command = False
        elif re.match(r"^    command:\s*$", line):
            commands[service or "?"] = []
            in_command = True
        elif in_command and re.match(r"^      - ", line):
            commands[service or "?"].append(line.strip()[2:])
        elif in_command:
            in_command = False
    expand = re.compile(r"\$\{[A-Z_]+:-([^}]*)\}")
    return {k: [expand.sub(lambda m: m.group(1), a) for a in v] for k, v in commands.items()}


def test_the_image_copies_every_package_of_the_distribution() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    folders = pyproject["tool"]["setuptools"]["package-dir"].values()
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    for folder in folders:
        assert f"COPY {folder} {folder}" in dockerfile, folder


@pytest.mark.parametrize("service", ["router", "local", "remote"])
def test_compose_commands_parse_with_the_real_command_line(service: str) -> None:
    argv = _compose_commands()[service]
    assert argv, f"no command for {service}"
    args = build_parser(argv).parse_args(argv)
    assert args.command == service
