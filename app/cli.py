"""The ``swingfree`` command line (docs/interfaces.md section 2). Each subcommand lives in ``app/commands/``."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from app.errors import USER_ERRORS
from app.recording.library import recover_on_start

#: Subcommand modules; each defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: tuple[str, ...] = (
    "app.commands.fly",
    "app.commands.metrics",
    "app.commands.check_gains",
    "app.commands.serve",
    "app.commands.report",
    "app.commands.export",
    "app.commands.flights",
    "app.commands.recover",
    "app.commands.mocap_sim",
    "app.commands.mocap_bridge",
    "app.commands.identify",
    "app.commands.replay",
    "app.commands.sweep",
    "app.commands.tune",
    "app.commands.suggest",
)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def add_common_options(parser: argparse.ArgumentParser) -> None:
    """Options every subcommand accepts (docs/interfaces.md section 2, "Common options")."""
    parser.add_argument(
        "--config", metavar="FILE", help="TOML config file ([gains], [plant], [scenario], ...)"
    )
    parser.add_argument("--vehicle", default=None, help="vehicle name in zenoh keys (default quad1)")
    parser.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[])
    parser.add_argument("--zenoh-listen", metavar="ENDPOINT", action="append", default=[])
    parser.add_argument(
        "--zenoh-config", metavar="FILE", default=None, help="zenoh JSON5 config (TLS, auth, access control)"
    )
    parser.add_argument("--mavlink", metavar="URL", default=None, help="pymavlink connection string")
    parser.add_argument(
        "--flights", metavar="DIR", default=None, help="flight library folder (default ./flights)"
    )


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``only`` (a command's name), that command's options alone, the others
    listed by name: what ``main`` parses (the options of all fifteen cost a tenth of a second the first time
    and 13 ms after, per process)."""
    parser = OneLineParser(
        prog="swingfree", description="Ground station for a quadrotor with a slung payload."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for module_name in COMMANDS:
        module = importlib.import_module(module_name)
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        if only is None or only == module.NAME:
            add_common_options(p)
            module.add_arguments(p)
        p.set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    args = build_parser(words[0] if words and not words[0].startswith("-") else None).parse_args(argv)
    try:
        # Interrupted flights in the library become readable logs (one directory listing when none are).
        recover_on_start(args)
        return int(args.run(args))
    except USER_ERRORS as exc:
        print(f"swingfree {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swingfree {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line, unless the user asks for the traceback
        if os.environ.get("SWINGFREE_DEBUG"):
            raise
        print(
            f"swingfree {args.command}: internal error: {type(exc).__name__}: {exc} "
            "(set SWINGFREE_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
