"""Command line: ``thickwall fit | build | compare | demo | phantom | batch``.

:func:`main` takes the argument list and returns the exit code: 0 on success, 2 on
bad input (one line on stderr, nothing written), 3 when the wall is not valid.
Library errors become messages here and only here.
"""

from __future__ import annotations

import argparse
import logging
import sys

from .. import __version__
from ..errors import InvalidWallError, ThickwallError
from . import batch, build, compare, demo, fit, phantom

__all__ = ["main", "run"]

COMMANDS = {"fit": fit, "build": build, "compare": compare, "demo": demo, "phantom": phantom, "batch": batch}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit code 2, as for every other bad input
        self.exit(2, f"thickwall: error: {message}\n")


def parser() -> argparse.ArgumentParser:
    top = _Parser(prog="thickwall", description="Thick-walled hexahedral meshes of hollow organs.")
    top.add_argument("--version", action="version", version=f"thickwall {__version__}")
    sub = top.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, module in COMMANDS.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.add_argument("-q", "--quiet", action="store_true", help="no progress or log lines")
        p.add_argument("-v", "--verbose", action="store_true", help="debug log lines")
    return top


def main(argv: list[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    try:
        args = parser().parse_args(argv)
    except SystemExit as done:  # --help, --version, or a usage error already printed
        return int(done.code or 0)
    level = logging.WARNING if args.quiet else logging.DEBUG if args.verbose else logging.INFO
    logging.basicConfig(level=level, format="thickwall: %(message)s", stream=sys.stderr, force=True)
    for noisy in ("matplotlib", "PIL"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    try:
        return COMMANDS[args.command].run(args)
    except InvalidWallError as err:
        print(f"thickwall: invalid wall: {err}", file=sys.stderr)
        return 3
    except ThickwallError as err:
        print(f"thickwall: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"thickwall: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("thickwall: interrupted; nothing was written", file=sys.stderr)
        return 130


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
