"""What goes to and comes back from a Stan optimizer run: the data file, the termination
message of CmdStan's console output and the optimum's parameter vectors."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf.stan_json import dumps_stan_data
from pystanfldcrf.structure import PARAM_GROUPS

__all__ = ["optimum", "termination", "write_stan_data"]


def write_stan_data(data: dict[str, Any], folder: str | os.PathLike[str]) -> str:
    """Write a Stan data dict as JSON into ``folder``; returns the file's path.

    cmdstanpy accepts a data file in place of a dict; its own writer (stanio) encodes
    nested lists number by number in Python (about 2 s for 15,000 x 29 frames). The text
    comes from :func:`pystanfldcrf.stan_json.dumps_stan_data` (orjson, else the standard
    library): shortest round-trip floats, so Stan reads exactly the values given.
    """
    path = os.path.join(os.fspath(folder), "data.json")
    with open(path, "wb") as fh:
        fh.write(dumps_stan_data(data))
    return path


def termination(stdout_file: str | None) -> tuple[bool, str, int | None, int | None]:
    """(converged, reason, iterations, gradient evaluations) from CmdStan's console."""
    if not stdout_file or not os.path.exists(stdout_file):
        return False, "no optimizer output", None, None
    text = Path(stdout_file).read_text(errors="replace")
    reason = "optimizer output has no termination message"
    m = re.search(r"Optimization terminated (normally|with error):\s*\n\s*(.+)", text)
    if m:
        reason = m.group(2).strip()
    converged = reason.startswith("Convergence detected")
    n_iter = n_evals = None
    for line in text.splitlines():
        tok = line.split()
        if len(tok) >= 7 and tok[0].isdigit():
            try:
                float(tok[1])
                n_iter, n_evals = int(tok[0]), int(tok[6])
            except ValueError:
                continue
    return converged, reason, n_iter, n_evals


def optimum(fit: Any) -> tuple[dict[str, np.ndarray], float]:
    """The parameter vectors (one per group of :data:`PARAM_GROUPS`) and the objective
    (``lp__``) of a ``CmdStanMLE``."""
    values = fit.stan_variables()
    vectors = {g: np.atleast_1d(np.asarray(values.get(g, []), dtype=float)).ravel()
               for g in PARAM_GROUPS}  # zero-size vectors (L = 1: no influence) are absent
    return vectors, float(fit.optimized_params_dict["lp__"])
