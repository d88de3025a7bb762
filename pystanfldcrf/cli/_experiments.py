"""What the experiment commands (reproduce, benchmark) share: the JAAD folder, executor
and seed options, the executor around the run, comma-separated lists, and the command
line a report quotes."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Callable


def add_experiment_options(p: argparse.ArgumentParser, *, out: str, quick: str, models: str,
                           models_help: str, seed_help: str, cache_help: str) -> None:
    """The options of every experiment command: --data, --out (default ``out``, or
    ``out``/quick with --quick), --quick, --models (default ``models``), --seed,
    --cache-dir and the executor options (:func:`add_executor_options`)."""
    p.add_argument("--data", default=None,
                   help="JAAD folder (default: $JAAD_ROOT, else ../shared/data/JAAD)")
    p.add_argument("--out", default=None,
                   help=f"output folder (default {out}, or {out}/quick with --quick)")
    p.add_argument("--quick", action="store_true", help=quick)
    p.add_argument("--models", default=models, help=models_help)
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--cache-dir", default=None, help=cache_help)
    add_executor_options(p)


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """--jobs and --scheduler: where the fits run (:func:`with_executor`)."""
    p.add_argument("--jobs", type=int, default=1, help="parallel fit processes (default 1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="run the fits on a Dask cluster: a scheduler address "
                        "(tls://HOST:8786, or tcp:// on a trusted network) or 'local' for "
                        "a LocalCluster of --jobs workers (default: local processes)")
    tls = "for a tls:// scheduler (default: Dask's distributed.comm.tls configuration)"
    p.add_argument("--tls-ca-file", default=None, metavar="PEM",
                   help=f"CA certificate of the cluster, {tls}")
    p.add_argument("--tls-cert", default=None, metavar="PEM",
                   help=f"this client's certificate, {tls}")
    p.add_argument("--tls-key", default=None, metavar="PEM",
                   help=f"this client's private key, {tls}")


def with_executor(run: Callable[[argparse.Namespace], int]
                  ) -> Callable[[argparse.Namespace], int]:
    """``run(args)`` with ``args.executor`` made from --scheduler / --jobs (closed after);
    --jobs below 1 is refused (exit 2) before anything starts."""
    def wrapped(args: argparse.Namespace) -> int:
        from ..evaluation.executors import make_executor

        if args.jobs < 1:
            print("error: --jobs must be at least 1", file=sys.stderr)
            return 2
        try:
            args.executor = make_executor(
                args.scheduler, args.jobs,
                tls={"ca_file": args.tls_ca_file, "cert": args.tls_cert, "key": args.tls_key})
        except (ImportError, OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        if args.scheduler:
            print(f"fits on {args.executor.name} (dashboard: {args.executor.dashboard_link})")
        with args.executor:
            return run(args)
    return wrapped


def comma_list(text: str | None) -> list[str]:
    """The non-empty items of a comma-separated option value."""
    return [s.strip() for s in (text or "").split(",") if s.strip()]


def command_line(command: str) -> str:
    """``command`` (e.g. "pystanfldcrf reproduce jaad") with the arguments this process was
    given after its last word, quoted for a shell."""
    last = command.split()[-1]
    if last not in sys.argv:
        return command
    return " ".join([command, *map(shlex.quote, sys.argv[sys.argv.index(last) + 1:])])
