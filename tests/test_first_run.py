"""A clean first run: the programs a command will fit are compiled up front with one line
on screen, and a library fit passes on none of cmdstanpy's INFO chatter."""

from __future__ import annotations

import io
import logging

import numpy as np
import pytest

from pystanfldcrf import FLDCRF, toolchain
from pystanfldcrf.cli import _programs
from pystanfldcrf.estimator import stan_file


def test_pending_builds_sees_an_empty_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path))
    assert toolchain.pending_builds([stan_file("fldcrf")]) == [stan_file("fldcrf")]


def test_ensure_programs_says_what_it_compiles(tmp_path, monkeypatch):
    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path))
    built = []
    monkeypatch.setattr(toolchain, "compile", lambda path: built.append(path))
    out = io.StringIO()
    assert _programs.ensure_programs(("fldcrf", "fldcrf_reference"), stream=out) == 2
    assert "compiling 2 Stan programs, first run only" in out.getvalue()
    assert built == [stan_file("fldcrf"), stan_file("fldcrf_reference")]


def test_commands_that_fit_fldcrf_build_first():
    from pystanfldcrf.cli import build_parser

    parser = build_parser()
    assert _programs.needs_fldcrf(parser.parse_args(["demo"]))
    assert _programs.needs_fldcrf(parser.parse_args(["reproduce", "jaad", "--models",
                                                     "lstm,fldcrf"]))
    assert not _programs.needs_fldcrf(parser.parse_args(["reproduce", "jaad", "--models",
                                                         "lstm"]))
    assert not _programs.needs_fldcrf(parser.parse_args(["toolchain"]))


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@pytest.mark.compiler
def test_a_fit_passes_on_no_cmdstanpy_info_lines():
    logger = logging.getLogger("cmdstanpy")
    handler = _Records()
    logger.addHandler(handler)
    before = logger.level
    logger.setLevel(logging.INFO)
    try:
        rng = np.random.default_rng(0)
        X = [rng.normal(size=(12, 2)) for _ in range(4)]
        y = [(x[:, 0] > 0).astype(int) for x in X]
        FLDCRF(n_layers=1, n_states=1, random_state=0).fit(X, y)
        assert logger.level == logging.INFO            # restored after the call
        logger.info("after the fit")                   # the logger itself still works
    finally:
        logger.removeHandler(handler)
        logger.setLevel(before)
    infos = [r.getMessage() for r in handler.records if r.levelno < logging.WARNING]
    assert infos == ["after the fit"]
