"""The ``cmdp`` command. Exit codes: 0 done, 2 bad input (the message names the bad value and the valid
ones), 1 any other failure."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from types import ModuleType

from cmdp.commands import COMMANDS
from cmdp.errors import BadInputError


def _available_commands() -> dict[str, tuple[str, str]]:
    found = {}
    for name, (module, helptext) in COMMANDS.items():
        if importlib.util.find_spec(module) is not None:
            found[name] = (module, helptext)
    return found


def build_parser(argv: list[str]) -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser],
                                           dict[str, ModuleType]]:
    """The ``cmdp`` parser for ``argv``, its subcommand parsers and the modules of the commands it set up
    (only the chosen one's flags are added: the train flags depend on --algo)."""
    commands = _available_commands()
    parser = argparse.ArgumentParser(
        prog="cmdp", description="Safe RL as constrained MDPs.",
        epilog="`cmdp COMMAND --help` describes a command's flags. Exit codes: 0 done, 2 bad input (the message "
               "names the bad value and the valid ones), 1 any other failure (--debug shows its traceback).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{" + ",".join(commands) + "}")
    modules, parsers = {}, {}
    # The train parser depends on --algo (each algorithm adds its own flags), so build only what is asked.
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (module_name, helptext) in commands.items():
        p = parsers[name] = sub.add_parser(name, help=helptext, description=helptext)
        p.add_argument("--debug", action="store_true", help="show the full traceback when the command fails")
        if name == chosen:
            modules[name] = importlib.import_module(module_name)
            try:
                modules[name].add_arguments(p, argv)
            except BadInputError as err:
                parser.exit(2, f"cmdp {name}: error: {err}\n")
    return parser, parsers, modules


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, _, modules = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(modules[args.command].run(args) or 0)
    except BadInputError as err:
        print(f"cmdp {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 (the CLI reports every failure as exit code 1)
        print(f"cmdp {args.command}: failed: {type(err).__name__}: {err}", file=sys.stderr)
        if args.debug:
            raise
        return 1
