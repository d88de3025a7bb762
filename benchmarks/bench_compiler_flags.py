"""Compiler flags of the wheel toolchain: the FLDCRF program built several ways, side by side.

    .venv/bin/python benchmarks/bench_compiler_flags.py            # log_prob + 2/3 BFGS fit
    .venv/bin/python benchmarks/bench_compiler_flags.py --no-fit   # log_prob only

For each variant (portable: the flags without -march; -march=native; -march=native with
-ffp-contract=fast) the script builds stan/fldcrf.stan and the front end (cached by their
flags) and measures, on bench_fldcrf.py's JAAD-sized synthetic problem, the CPU time of
one log density + gradient evaluation (the executable's log_prob method; bench_fldcrf's
time_log_prob) for 1/1 and 2/3, and a 2/3 BFGS fit (Stan CPU time, iterations,
objective). Variants run one after another in one process, so compare ratios; the load
average is printed with every row.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from bench_fldcrf import child_cpu, synthetic, time_log_prob  # the script's own folder

from pystanfldcrf import FLDCRF, toolchain  # noqa: E402
from pystanfldcrf.structure import Layout  # noqa: E402

VARIANTS = {
    "portable": None,
    "native": ("-march=native",),
    "native+contract": ("-march=native", "-ffp-contract=fast"),
}


def use_variant(flags: tuple[str, ...] | None) -> None:
    if flags is None:
        os.environ["PYSTANFLDCRF_PORTABLE"] = "1"
    else:
        os.environ.pop("PYSTANFLDCRF_PORTABLE", None)
        toolchain.NATIVE_FLAGS = flags


def unfitted(L: int, N: int, xs, ys) -> FLDCRF:
    """An FLDCRF with the layout of (L, N) for time_log_prob (random parameters)."""
    m = FLDCRF(n_layers=L, n_states=N, partition="full", sigma2=1.0, random_state=0)
    m.layout_ = Layout.build(2, N, L, xs[0].shape[1], None)
    return m


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-fit", action="store_true", help="log_prob timings only")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args(argv)
    xs, ys = synthetic(100, 150, 29, seed=0)
    results = {}
    for name in args.variants:
        use_variant(VARIANTS[name])
        t0 = time.perf_counter()
        exe = str(toolchain.compile(toolchain.find_program("fldcrf")).exe_file)
        print(f"{name}: flags {' '.join(toolchain._cxxflags(False))}; build/lookup "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        row = {}
        for L, N in [(1, 1), (2, 3)]:
            rng = np.random.default_rng(0)
            _, cpu = time_log_prob(unfitted(L, N, xs, ys), xs, ys, 21, rng, exe=exe,
                                   with_cpu=True)
            row[f"{L}/{N}"] = cpu
            print(f"  {name} {L}/{N}: log density + gradient {cpu * 1e3:.1f} ms CPU "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)
        if not args.no_fit:
            m = FLDCRF(n_layers=2, n_states=3, partition="full", sigma2=1.0,
                       algorithm="bfgs", random_state=0)
            t0, c0 = time.perf_counter(), child_cpu()
            m.fit(xs, ys)
            row["fit_wall"], row["fit_cpu"] = time.perf_counter() - t0, child_cpu() - c0
            row["objective"], row["iter"] = m.objective_, m.n_iter_
            print(f"  {name} 2/3 BFGS fit: {row['fit_wall']:.1f} s wall, {row['fit_cpu']:.1f} s "
                  f"Stan CPU, {m.n_iter_} iterations, objective {m.objective_:.9f} "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)
        results[name] = row
    base = results.get(args.variants[0])
    print(f"\nratios to {args.variants[0]} (CPU time):")
    for name, row in results.items():
        parts = [f"{k} {base[k] / row[k]:.2f}x faster" for k in ("1/1", "2/3", "fit_cpu")
                 if k in row]
        if "objective" in row:
            parts.append(f"objective {row['objective']:.9f}")
        print(f"  {name}: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
