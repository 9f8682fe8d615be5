"""The ``telemap`` command line: one entry point, one module per subcommand.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``. The
module of a subcommand is imported only when that subcommand is used, so ``telemap --help``
stays fast and a broken optional piece cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

from telemap.errors import TelemapError

# name -> (module implementing add_arguments/run, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("telemap.cli.demo", "run a router and both sites on loopback with a virtual operator"),
    "local": ("telemap.cli.runner", "run the local site (the operator's robot)"),
    "remote": ("telemap.cli.runner", "run the remote site (the robot in the remote workspace)"),
    "router": ("telemap.cli.router", "run a Zenoh router from Python"),
    "view": ("telemap.cli.view", "open a run's Rerun recording in a viewer"),
    "plot-mapping": (
        "telemap.cli.plot_mapping",
        "draw the paper's Figure 3: grids under each mapping",
    ),
    "experiment": ("telemap.cli.experiment", "run a sweep of trials: rows, statistics, report"),
}


def _load(name: str) -> Any:
    """The subcommand's ``add_arguments``/``run`` pair (the two sites share one runner)."""
    module: ModuleType = importlib.import_module(COMMANDS[name][0])
    return module.command(name) if hasattr(module, "command") else module


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """Build the parser; only the chosen subcommand's module is imported."""
    parser = argparse.ArgumentParser(
        prog="telemap",
        description="Bilateral teleoperation with object-adaptive mapping over Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            _load(name).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``telemap`` console script."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(_load(args.command).run(args))
    except TelemapError as exc:
        print(f"telemap {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
