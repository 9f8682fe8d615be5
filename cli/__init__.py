"""The ``telemap`` command line: one entry point, one module per subcommand.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``. The
module of a subcommand is imported only when that subcommand is used, so ``telemap --help``
stays fast and a broken optional piece cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any, NoReturn

from telemap.errors import TelemapError

# name -> (module implementing add_arguments/run, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("telemap.cli.demo", "run a router and both sites on loopback with a virtual operator"),
    "local": ("telemap.cli.runner", "run the local site (the operator's robot)"),
    "remote": ("telemap.cli.runner", "run the remote site (the robot in the remote workspace)"),
    "router": ("telemap.cli.router", "run a Zenoh router from Python"),
    "certs": ("telemap.cli.certs", "make throw-away certificates and passwords for --secure"),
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


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``telemap <command>: error: ...``.

    argparse prints the usage first; a bad value on a long command line then hides
    under it. ``--help`` shows the usage.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


_NEGATIVE = re.compile(r"^-\.?[0-9]")


def join_negative_values(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """``--latency -5ms`` → ``--latency=-5ms``, so that argparse does not read the value
    ``-5ms`` as an option (and say "expected one argument"); the option's own check then
    says what is wrong with the value.
    """
    takes_value = {
        o
        for action in _all_actions(parser)
        if action.nargs is None and action.option_strings
        for o in action.option_strings
    }
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in takes_value and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _all_actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The actions of ``parser`` and of its subcommands' parsers (those that were built)."""
    actions = list(parser._actions)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                actions += _all_actions(sub)
    return actions


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """Build the parser; only the chosen subcommand's module is imported."""
    parser = OneLineParser(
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
    args = parser.parse_args(join_negative_values(parser, args_list))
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
