"""Studies of the JAAD experiment. Each module is one bounded study whose docstring states
its variants and selection rule; run one as
``python -m pystanfldcrf.experiments.jaad.studies.<name> --help``."""

from __future__ import annotations

import argparse
import os
import sys

from pystanfldcrf.experiments.reporting import publish


def study_parser(doc: str | None) -> argparse.ArgumentParser:
    """A study's command line: described by the first line of its docstring ``doc``, with
    the ``--jaad`` folder option every JAAD study has."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    ap.add_argument("--jaad", default=None, help="JAAD folder (default: as reproduce jaad)")
    return ap


def publish_choice(out: str | os.PathLike[str], lines: list[str], chosen, wall: float) -> int:
    """Write a selection round's page ``lines`` to ``out`` and say so with its choice and run
    time (seconds); the study's exit code, 0."""
    publish(out, lines)
    print(f"wrote {out} ({wall / 60:.1f} min); chosen: {chosen}", file=sys.stderr)
    return 0
