"""The ``pystanfldcrf`` command line.

:data:`COMMANDS` names each sub-command and the module of this package that defines it.
A command module holds ``HELP`` (its line in ``pystanfldcrf --help``), ``DESCRIPTION``,
``EPILOG`` (the examples, line breaks kept), ``add_arguments(parser)`` and ``run(args)``
(returns the exit code; a command that only groups sub-commands, such as ``reproduce``,
has no ``run`` and prints its help). :func:`build_parser` makes every command's parser
the same way from those. Commands only parse options, call the library and print; what
several share lives in the private modules :mod:`._table_commands` (the table commands
fit, predict, evaluate, stan-data: column, feature and model options, the model file,
error reporting) and :mod:`._experiments` (reproduce, benchmark: data, output, seed and
executor options, the executor around the run).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable

from ._parsers import add_command

#: command name -> the module (in this package) that defines it, in the order --help lists them
COMMANDS = {
    "toolchain": "toolchain",
    "features": "features_cmd",
    "reproduce": "reproduce",
    "benchmark": "benchmark",
    "demo": "demo",
    "fit": "fit",
    "predict": "predict",
    "evaluate": "evaluate",
    "stan-data": "stan_data",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pystanfldcrf",
        description="Pedestrian intention prediction with Factored Latent-Dynamic CRFs (Stan).",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        command = importlib.import_module(f"{__name__}.{module}")
        p = add_command(sub, name, help=command.HELP, description=command.DESCRIPTION,
                        epilog=command.EPILOG)
        p.set_defaults(func=getattr(command, "run", None) or _usage(p))
        command.add_arguments(p)
    return parser


def _usage(parser: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    """The ``func`` of a command that only groups sub-commands: its help, exit code 2."""
    def run(args: argparse.Namespace) -> int:
        parser.print_help()
        return 2
    return run


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        from ._programs import ensure_programs, needs_fldcrf

        if needs_fldcrf(args):
            ensure_programs()
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
