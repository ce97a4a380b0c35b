"""The ``rths`` command line.

Each subcommand lives in its own module of this package that defines ``register(subparsers)``;
add the module name to ``_COMMANDS``.  Only the kinds of :mod:`rths.errors` are reported as one
line: a user mistake (:class:`~rths.errors.UserError`, raised where the input is read) with exit
status 2, an aborted test (a silent link, a protocol error) with exit status 1.  Anything else is
a bug and keeps its traceback (exit status 1); ``rths --debug`` shows the traceback of a reported
error too.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
import traceback
from importlib import import_module

from rths.errors import RthsError, UserError, did_you_mean, exit_code

__all__ = ["main", "build_parser", "UserError"]

_COMMANDS = [
    "run",         # rths run: a whole distributed test
    "site",        # rths site numerical|experimental|emulator
    "analyze",     # rths analyze, rths replay
    "benchmark",   # rths benchmark vrths
    "simulate",    # rths simulate
    "controllers", # rths controllers
    "identify",    # rths identify
    "track",       # rths track
    "emulator",    # rths emulator
    "certs",       # rths certs: a test's CA and site certificates
    "router",      # rths router: the zenoh router sites behind firewalls connect out to
    "campaign",    # rths campaign: many benchmark runs, batched, on Dask
    "schema",      # rths schema: the JSON Schema of test definitions, for editors
]



class _ArgumentError(UserError):
    """A flag argparse refused (raised instead of argparse's usage-and-exit)."""

    def __init__(self, message: str, prog: str) -> None:
        super().__init__(message)
        self.prog = prog


_CHOICE = re.compile(r"argument (\S+?)(?:/\S+)?: invalid choice: '([^']*)' \(choose from (.*)\)")


class _Parser(argparse.ArgumentParser):
    """argparse, with a refused flag as one line naming it and the fix (no usage dump)."""

    def error(self, message: str):
        m = _CHOICE.fullmatch(message)
        if m:
            flag, value, choices = m.groups()
            names = choices.replace(chr(39), "")
            message = f"{flag} {value!r} is unknown{did_you_mean(value, names.split(', '))}; choose one of: {names}"
        else:
            message = message.removeprefix("argument ")
            flag, sep, rest = message.partition(": ")
            if sep and rest.startswith(flag.split("/")[0] + " "):   # "--rate: --rate must be ..."
                message = rest
        raise _ArgumentError(message, self.prog)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rths",
        description="Distributed real-time hybrid simulation of structures.",
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of a reported error too")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _COMMANDS:
        import_module(f"rths.cli.{name}").register(sub)
    return parser


def _with_suggestions(parser: argparse.ArgumentParser, argv: list[str] | None, message: str) -> str:
    """``unrecognized arguments: --durtion 5`` with the flag the command has that is nearest."""
    if not message.startswith("unrecognized arguments:"):
        return message
    argv = sys.argv[1:] if argv is None else argv
    target: argparse.ArgumentParser = parser
    command: list[str] = []
    for word in (a for a in argv if not a.startswith("-")):   # down to the (sub)command named
        sub = next((a for a in target._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or word not in sub.choices:
            break
        target, command = sub.choices[word], command + [word]
    if not command:
        return message
    flags = [o for a in target._actions for o in a.option_strings]
    words = [f"{w}{did_you_mean(w, flags)}" if w.startswith("-") else w for w in message.split(":", 1)[1].split()]
    return f"unrecognized arguments: {' '.join(words)}; see `rths {' '.join(command)} --help`"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _ArgumentError as exc:
        print(f"{exc.prog}: error: {_with_suggestions(parser, argv, str(exc))}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="rths %(name)s: %(levelname)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except RthsError as exc:   # a user's mistake or an aborted test; anything else is a bug
        if args.debug:
            traceback.print_exc()
        print(f"rths {args.command}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        print(f"rths {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
