"""The ``pystanfldcrf`` command line.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the
parsed arguments, returning an exit code). Commands only parse options, call the
library and print; what several share lives in the private modules :mod:`._table_commands` (the
table commands fit, predict, evaluate, stan-data: column, feature and model options, the
model file, error reporting) and :mod:`._experiments` (reproduce, benchmark: data, output,
seed and executor options, the executor around the run).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Module names (in this package) of the sub-commands, in the order --help lists them.
COMMAND_MODULES = [
    "toolchain",
    "features_cmd",
    "reproduce",
    "benchmark",
    "demo",
    "fit",
    "predict",
    "evaluate",
    "stan_data",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pystanfldcrf",
        description="Pedestrian intention prediction with Factored Latent-Dynamic CRFs (Stan).",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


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
