"""Studies of the JAAD experiment. Each module is one bounded study whose docstring states
its variants and selection rule; run one as
``python -m pystanfldcrf.experiments.jaad.studies.<name> --help``."""

from __future__ import annotations

import argparse


def study_parser(doc: str | None) -> argparse.ArgumentParser:
    """A study's command line: described by the first line of its docstring ``doc``, with
    the ``--jaad`` folder option every JAAD study has."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    ap.add_argument("--jaad", default=None, help="JAAD folder (default: as reproduce jaad)")
    return ap
