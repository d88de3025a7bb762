"""`pystanfldcrf toolchain`: show the Stan toolchains, install one, build the front end,
locate executables."""

from __future__ import annotations

import argparse
import sys

from pystanfldcrf import stan_wheels, toolchain

HELP = "show, install or build the Stan toolchain"
DESCRIPTION = ("Show which Stan toolchain compiles programs here (a real CmdStan, or the "
               "offline build from an httpstan wheel's C++ parts) and which Stan versions "
               "are installed, install another Stan version, build the front end, or print "
               "the executable of a Stan program. The default Stan version is the newest "
               "installed one (or $PYSTANFLDCRF_STAN_VERSION).")

EPILOG = """examples:
  pystanfldcrf toolchain                    # which toolchain, Stan version, cache folder
  pystanfldcrf toolchain --install 2.39     # fetch Stan 2.39 (httpstan 4.17.0's C++ parts)
  pystanfldcrf toolchain --build            # compile the C++ front end ahead of time
  pystanfldcrf toolchain --stan 2.35 --path fldcrf   # compile (if needed), print the exe
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--install", metavar="VERSION", choices=sorted(stan_wheels.WHEELS),
                   help="download the httpstan wheel of this Stan version from the package "
                        "index into the build cache (choices: %(choices)s)")
    p.add_argument("--stan", metavar="VERSION",
                   help="the Stan version to build or describe (default: "
                        "$PYSTANFLDCRF_STAN_VERSION, else the newest installed)")
    p.add_argument("--build", action="store_true",
                   help="compile the CmdStan-compatible front end now (wheel toolchain)")
    p.add_argument("--path", metavar="PROGRAM",
                   help="a Stan file or a shipped program name (e.g. fldcrf): compile it if "
                        "needed and print the executable's path")
    p.add_argument("--force", action="store_true", help="rebuild (or reinstall) even if cached")


def run(args: argparse.Namespace) -> int:
    version = args.stan
    try:
        if args.install:
            print(f"Installing Stan {args.install} (httpstan "
                  f"{stan_wheels.WHEELS[args.install]}, about 35 MB)...", flush=True)
            wheel = stan_wheels.install(args.install, force=args.force)
            print(f"installed: {wheel.describe()}")
            version = version or wheel.stan_version
        if args.path:
            model = toolchain.compile(toolchain.find_program(args.path), force=args.force,
                                      stan_version=version)
            print(model.exe_file)
            return 0
        if args.build:
            try:
                current = toolchain.info(version)
            except RuntimeError:   # no usable Stan yet: build_frontend installs it
                current = None
            if current is not None and current.toolchain == "cmdstan":
                print(f"Using CmdStan at {current.cmdstan_path}: nothing to build.")
            else:
                print("Building the Stan front end (about a minute the first time)...",
                      flush=True)
                obj = toolchain.build_frontend(force=args.force, stan_version=version)
                print(f"front end: {obj}")
        print(toolchain.info(version))
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
