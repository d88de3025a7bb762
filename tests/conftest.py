"""Suite-wide set-up: build the shipped Stan programs before the tests run.

The suite runs in parallel (``pytest -n 2``, pytest-xdist; ``make test`` does that). So
that no test waits on a compile another test started, the controlling process compiles
every shipped program the tests use up front, as many at once as there are compile slots
(PYSTANFLDCRF_COMPILE_SLOTS, default 2), before any worker starts. Cached builds make this
a no-op. ``PYSTANFLDCRF_PRECOMPILE=0`` skips it (a test then compiles what it needs).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

#: (program, threads) of every shipped build the tests compile
PROGRAMS = (
    ("fldcrf", False),
    ("fldcrf_multilabel", False),
    ("fldcrf_reference", False),
    ("fldcrf_multilabel_reference", False),
    ("fldcrf_reference", True),
)


def _compile_slots() -> int:
    try:
        return max(1, int(os.environ.get("PYSTANFLDCRF_COMPILE_SLOTS", "2")))
    except ValueError:
        return 1


def _wanted(config) -> bool:
    if os.environ.get("PYSTANFLDCRF_PRECOMPILE", "1") == "0":
        return False
    if hasattr(config, "workerinput"):          # an xdist worker: the controller did it
        return False
    if config.option.collectonly:
        return False
    return "not compiler" not in (config.option.markexpr or "")


def pytest_sessionstart(session) -> None:
    if not _wanted(session.config):
        return
    from pystanfldcrf import toolchain

    start = time.perf_counter()
    wheel = toolchain.info().toolchain == "httpstan-wheel"

    def build(item: tuple[str, bool]) -> bool:
        name, threads = item
        if not wheel:
            toolchain.compile(toolchain.find_program(name), threads=threads)
            return False
        return toolchain.build(toolchain.find_program(name), threads=threads).built

    with ThreadPoolExecutor(max_workers=_compile_slots()) as pool:
        if wheel:   # both front ends first, in parallel (each model build links one)
            list(pool.map(lambda threads: toolchain.build_frontend(threads=threads),
                          (False, True)))
        fresh = sum(pool.map(build, PROGRAMS))
    if fresh:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(f"compiled {fresh} Stan program(s) ahead of the tests in "
                                f"{time.perf_counter() - start:.0f} s")
