"""A folder that imitates a CmdStan installation for cmdstanpy (helper of the fault tests).

``make_fake_cmdstan(home, wheel_cache)`` writes ``home/makefile`` (CMDSTAN_VERSION and a
``make PROGRAM`` rule, as cmdstanpy calls CmdStan's make) whose recipe builds PROGRAM from
PROGRAM.stan with this project's wheel toolchain and copies the executable (and a .hpp) to
PROGRAM, the way CmdStan writes them beside the program. Every call is appended to
``home/calls.jsonl``. With ``FAKE_CMDSTAN_READONLY=DIR`` in the environment, a target under
DIR fails like a write to a read-only folder (root ignores file permissions, so the test
cannot rely on chmod).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

MAKEFILE = """CMDSTAN_VERSION := 2.36.0
makefile: ;
%: %.stan
\t@"{python}" "{script}" "$@" "$(STAN_THREADS)" $(STANCFLAGS)
"""


def make_fake_cmdstan(home: Path, wheel_cache: Path | None = None) -> Path:
    home.mkdir(parents=True, exist_ok=True)
    (home / "makefile").write_text(MAKEFILE.format(python=sys.executable,
                                                   script=Path(__file__).resolve()))
    settings = {"wheel_cache": str(wheel_cache) if wheel_cache else None}
    (home / "fake.json").write_text(json.dumps(settings))
    return home


def calls(home: Path) -> list[dict]:
    path = home / "calls.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _main(argv: list[str]) -> int:
    target = Path(argv[0]).resolve()
    threads = argv[1].upper() == "TRUE"
    includes: list[str] = []
    for flag in argv[2:]:
        if flag.startswith("--include-paths="):
            includes += flag.split("=", 1)[1].split(",")
    home = Path.cwd()
    with open(home / "calls.jsonl", "a") as fh:
        fh.write(json.dumps({"target": str(target), "threads": threads,
                             "includes": includes, "pid": os.getpid()}) + "\n")
    readonly = os.environ.get("FAKE_CMDSTAN_READONLY")
    if readonly and target.is_relative_to(Path(readonly).resolve()):
        print(f"cannot create {target}: Read-only file system", file=sys.stderr)
        return 2
    settings = json.loads((home / "fake.json").read_text())
    if settings["wheel_cache"]:
        os.environ["PYSTANFLDCRF_CACHE"] = settings["wheel_cache"]
    else:
        os.environ.pop("PYSTANFLDCRF_CACHE", None)
    time.sleep(float(os.environ.get("FAKE_CMDSTAN_DELAY", "0")))
    from pystanfldcrf import toolchain

    try:
        result = toolchain.build(target.with_suffix(".stan"), include_paths=includes,
                                 threads=threads)
    except toolchain.StanCompileError as exc:
        print(exc, file=sys.stderr)
        return 1
    shutil.copy2(result.exe_file, target)
    for name in toolchain.SHARED_LIBRARIES:   # the executable finds them via runpath $ORIGIN
        shutil.copy2(result.exe_file.parent / name, target.parent / name)
    target.with_suffix(".hpp").write_text("// C++ of the model (fake CmdStan)\n")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
