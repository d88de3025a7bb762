"""Build the Stan programs a command will fit before it starts, saying so on screen.

The first run on a machine compiles the FLDCRF program (and the CmdStan-compatible front
end): a minute or two with no other output. :func:`ensure_programs` prints one line first,
"compiling N Stan programs, first run only", then builds them; later runs find them in the
build cache and print nothing.
"""

from __future__ import annotations

import sys
import time

#: the programs a command that fits FLDCRF models needs
FIT_PROGRAMS = ("fldcrf",)


def ensure_programs(programs: tuple[str, ...] = FIT_PROGRAMS, stream=None) -> int:
    """Compile the installed ``programs`` not in the build cache yet; returns how many."""
    from .. import toolchain
    from ..estimator import stan_file

    stream = sys.stderr if stream is None else stream
    pending = toolchain.pending_builds([stan_file(p) for p in programs])
    if not pending:
        return 0
    n = len(pending)
    print(f"compiling {n} Stan program{'s' if n != 1 else ''}, first run only "
          "(a minute or two) ...", file=stream, flush=True)
    t0 = time.perf_counter()
    for path in pending:
        toolchain.compile(path)
    print(f"compiled in {time.perf_counter() - t0:.0f} s", file=stream, flush=True)
    return n


def needs_fldcrf(args) -> bool:
    """Whether the parsed command line will fit FLDCRF models."""
    command = getattr(args, "command", None)
    if command in ("demo", "fit"):
        return True
    if command in ("reproduce", "benchmark"):
        models = getattr(args, "models", "") or ""
        return "fldcrf" in [m.strip() for m in models.split(",")]
    return False
