"""The one place that knows how cmdstanpy 1.3 and 2.x differ for this project.

Every other call into cmdstanpy uses keywords and methods that both accept
(``optimize``/``sample``/``log_prob`` with ``data`` first and keywords after it). What
differs is the model's constructor: cmdstanpy 2 compiles whenever it is given a Stan file
(with CmdStan's own stanc and make, which the wheel toolchain does not have), so an
executable built by :mod:`pystanfldcrf.toolchain` is handed to it alone.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
from typing import Any

import cmdstanpy

__all__ = ["MAJOR", "VERSION", "csv_files", "model_of_executable", "stdout_files"]

VERSION = importlib.metadata.version("cmdstanpy")
MAJOR = int(re.match(r"\d+", VERSION).group(0))


def model_of_executable(exe_file: str | os.PathLike[str],
                        stan_file: str | os.PathLike[str] | None = None
                        ) -> cmdstanpy.CmdStanModel:
    """A :class:`cmdstanpy.CmdStanModel` of an executable that is already built.

    cmdstanpy 1.3 also records the Stan file (``model.code()`` then shows the program);
    cmdstanpy 2 is given the executable only, so that it never tries to compile.
    """
    if MAJOR >= 2 or stan_file is None:
        return cmdstanpy.CmdStanModel(exe_file=str(exe_file))
    return cmdstanpy.CmdStanModel(stan_file=str(stan_file), exe_file=str(exe_file))


def stdout_files(fit: Any) -> list[str]:
    """The console transcripts of a fit's processes (cmdstanpy 1.3 keeps them on the
    fit's ``runset``, cmdstanpy 2 on the fit itself)."""
    runset = getattr(fit, "runset", None)
    if runset is not None:
        return list(runset.stdout_files)
    files = getattr(fit, "stdout_files", None)
    if files is None:
        single = getattr(fit, "stdout_file", None)
        files = [] if single is None else [single]
    return [str(f) for f in files]


def csv_files(fit: Any) -> list[str]:
    """The Stan CSV files of a fit (one per chain)."""
    runset = getattr(fit, "runset", None)
    if runset is not None:
        return list(runset.csv_files)
    files = getattr(fit, "csv_files", None)
    return [str(f) for f in files] if files is not None else [str(fit.csv_file)]
