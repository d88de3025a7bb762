"""`pystanfldcrf toolchain`: show the Stan toolchain, build the front end, locate executables."""

from __future__ import annotations

import argparse
import sys

from pystanfldcrf import toolchain

from ._parsers import add_command

EXAMPLES = """examples:
  pystanfldcrf toolchain                 # which toolchain, Stan version, cache folder
  pystanfldcrf toolchain --build         # compile the C++ front end ahead of time
  pystanfldcrf toolchain --path fldcrf   # compile (if needed) and print the executable
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = add_command(
        subparsers, "toolchain", help="show or build the Stan toolchain",
        description="Show which Stan toolchain compiles programs here (a real CmdStan, or "
                    "the offline build from the httpstan wheel), build its front end, or "
                    "print the executable of a Stan program.",
        epilog=EXAMPLES)
    p.add_argument("--build", action="store_true",
                   help="compile the CmdStan-compatible front end now (wheel toolchain)")
    p.add_argument("--path", metavar="PROGRAM",
                   help="a Stan file or a shipped program name (e.g. fldcrf): compile it if "
                        "needed and print the executable's path")
    p.add_argument("--force", action="store_true", help="rebuild even if cached")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.path:
        try:
            model = toolchain.compile(toolchain.find_program(args.path), force=args.force)
        except (FileNotFoundError, ValueError, toolchain.StanCompileError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(model.exe_file)
        return 0
    if args.build:
        current = toolchain.info()
        if current.toolchain == "cmdstan":
            print(f"Using CmdStan at {current.cmdstan_path}: nothing to build.")
        else:
            print("Building the Stan front end (about a minute the first time)...", flush=True)
            obj = toolchain.build_frontend(force=args.force)
            print(f"front end: {obj}")
    print(toolchain.info())
    return 0
