"""Compile Stan programs into executables that cmdstanpy drives like CmdStan's.

With a real CmdStan installation (``cmdstanpy.cmdstan_path()`` succeeds, for example
because ``CMDSTAN`` is set) :func:`compile` copies the program and its included files into
the cache folder and hands that copy to cmdstanpy's compilation, so the executable and
``.hpp`` that CmdStan writes beside the program land in the cache, never in the installed
package (which may be read-only). Otherwise it builds an executable offline from the
``httpstan`` wheel, which ships stanc3, the Stan/Stan Math headers and libtbb but no
command-line front end:

    stanc  program.stan -> program.hpp
    g++    program.hpp  -> program.o                 (one translation unit per model)
    g++    stan/frontend/cmdstan_frontend.cpp -> .o  (once per toolchain version)
    link   front end + model -> program              (cached executable)

A program may call C++ functions of its own (declared without a body in its functions
block, e.g. a log density with an analytic gradient): a line ``// user_header: FILE.hpp``
in the program names the header (relative to the program), or ``user_header=`` is
given. stanc then runs with ``--allow-undefined`` and the header is included ahead of
the model's C++ (``-include``), as CmdStan's USER_HEADER does; with a real CmdStan it
goes to cmdstanpy's ``user_header``. The header is hashed with the program's includes.

The wheel toolchain compiles for the CPU it runs on (``-march=native``) unless
``PYSTANFLDCRF_PORTABLE=1`` (:func:`arch_flags`), for executables shipped to machines of
other CPU types.

Builds are cached under :func:`cache_dir` by a hash of the Stan source, its included
files, the toolchain version, the compiler flags and, for -march=native builds, the host
CPU's identity (:func:`cpu_identity`). Each build happens in a temporary
folder that is renamed into place, under a file lock, so that several processes
compiling the same program at once build it once and all succeed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib.metadata
import importlib.resources
import importlib.util
import logging
import os
import platform
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import cmdstanpy
from filelock import FileLock, Timeout

from pystanfldcrf import cmdstanpy_compat, stan_wheels
from pystanfldcrf.atomic import atomic_path
from pystanfldcrf.stan_wheels import StanWheel, cache_dir

__all__ = [
    "BuildResult",
    "StanCompileError",
    "ToolchainInfo",
    "arch_flags",
    "build",
    "build_cmdstan",
    "build_frontend",
    "cache_dir",
    "compile",
    "cpu_identity",
    "find_program",
    "info",
    "pending_builds",
    "portable",
    "quiet_cmdstanpy",
    "stan_dir",
    "user_header_of",
]

log = logging.getLogger(__name__)

CXXFLAGS = (
    "-std=c++17",
    "-O3",
    "-pthread",
    "-D_REENTRANT",
    "-DBOOST_DISABLE_ASSERTS",
    "-Wno-deprecated-declarations",
    "-Wno-ignored-attributes",
)
# Added to CXXFLAGS unless PYSTANFLDCRF_PORTABLE=1: code for the CPU that compiles (the
# likelihood's Eigen loops run 2-3x faster with AVX2/AVX-512 and FMA than with SSE2).
NATIVE_FLAGS = ("-march=native",)
LIBS = ("-ltbb", "-lsundials_cvodes", "-lsundials_idas", "-lsundials_kinsol",
        "-lsundials_nvecserial")
_INCLUDE_RE = re.compile(r'^\s*#include\s+[<"]?([^>"\s]+)[>"]?', re.MULTILINE)
_USER_HEADER_RE = re.compile(r"^\s*//\s*user_header:\s*(\S+)\s*$", re.MULTILINE)
# Bumped whenever the way executables are built changes.
_BUILD_LAYOUT = "1"
# Bumped whenever only the way executables are linked changes (objects are reused).
# 2: the shared libraries sit beside the executable (runpath $ORIGIN), so a cached build
# keeps working when the environment (virtualenv) that built it is removed.
_LINK_LAYOUT = "2"
_RUNPATH = ("-Wl,-rpath,$ORIGIN",)
#: shared libraries of the wheel's lib folder that executables load at run time
SHARED_LIBRARIES = ("libtbb.so.2",)


class StanCompileError(RuntimeError):
    """stanc or the C++ compiler rejected a program; the message is theirs."""


@dataclasses.dataclass(frozen=True)
class ToolchainInfo:
    """Which toolchain compiles Stan programs here."""

    toolchain: str  # "cmdstan" (a real installation) or "httpstan-wheel"
    stan_version: str
    cache_dir: Path
    cmdstan_path: Path | None = None
    cmdstan_version: str | None = None
    httpstan_dir: Path | None = None
    frontend_built: bool = False
    code_generation: str = ""   # the wheel toolchain's -march flags (or "portable")
    available: tuple[str, ...] = ()   # every wheel toolchain here (Stan version, origin)

    def __str__(self) -> str:
        rows = [("toolchain", self.toolchain), ("stan version", self.stan_version)]
        if self.cmdstan_path is not None:
            rows += [("cmdstan path", str(self.cmdstan_path)),
                     ("cmdstan version", str(self.cmdstan_version))]
        if self.httpstan_dir is not None:
            rows += [("httpstan", str(self.httpstan_dir)),
                     ("front end built", "yes" if self.frontend_built else "no"),
                     ("code generation", self.code_generation)]
        rows.append(("cache", str(self.cache_dir)))
        for i, line in enumerate(self.available):
            rows.append(("installed" if i == 0 else "", line))
        return "\n".join(f"{k:16s} {v}" for k, v in rows)


@dataclasses.dataclass(frozen=True)
class BuildResult:
    """A compiled program: where it is and whether this call built it."""

    exe_file: Path
    stan_file: Path
    built: bool
    seconds: float


# ----------------------------------------------------------------------------- paths


def stan_dir() -> Path:
    """The installed ``stan/`` folder (Stan programs and the C++ front end)."""
    return Path(str(importlib.resources.files("pystanfldcrf.stan")))


def find_program(name: str | os.PathLike[str]) -> Path:
    """A Stan file: a path, or the name of a program shipped in ``stan/`` (``"fldcrf"``)."""
    path = Path(name)
    if path.suffix == ".stan" and path.exists():
        return path.resolve()
    shipped = stan_dir() / (path.name if path.suffix == ".stan" else f"{path.name}.stan")
    if shipped.exists():
        return shipped
    raise FileNotFoundError(f"Stan program not found: {name} (neither a file nor one of "
                            f"{sorted(p.stem for p in stan_dir().glob('*.stan'))})")


def _wheel(stan_version: str | None = None, *, install_missing: bool = True) -> StanWheel:
    """The wheel toolchain to build with (:func:`pystanfldcrf.stan_wheels.select`)."""
    try:
        return stan_wheels.select(stan_version, install_missing=install_missing)
    except RuntimeError as exc:
        if not stan_wheels.available() and importlib.util.find_spec("httpstan") is None:
            raise RuntimeError("httpstan is not installed: `pip install httpstan==4.13.0` "
                               "provides stanc and the Stan headers (or set CMDSTAN to a "
                               "CmdStan install)") from exc
        raise


def _httpstan_dir(stan_version: str | None = None) -> Path:
    return _wheel(stan_version).root


def _real_cmdstan() -> Path | None:
    """A real CmdStan installation as cmdstanpy sees it, or None."""
    try:
        return Path(cmdstanpy.cmdstan_path())
    except ValueError:
        return None


def _cmdstan_version(path: Path) -> str | None:
    makefile = path / "makefile"
    try:
        match = re.search(r"^CMDSTAN_VERSION\s*:=\s*(\S+)", makefile.read_text(), re.MULTILINE)
    except OSError:
        return None
    return match.group(1) if match else None


def _frontend_source() -> Path:
    return stan_dir() / "frontend" / "cmdstan_frontend.cpp"


def portable() -> bool:
    """True when $PYSTANFLDCRF_PORTABLE asks for binaries that run on any x86-64 CPU
    (no -march=native): for executables copied to workers of other CPU types."""
    value = os.environ.get("PYSTANFLDCRF_PORTABLE", "").strip().lower()
    if value in ("", "0", "false", "no", "off"):
        return False
    if value in ("1", "true", "yes", "on"):
        return True
    raise ValueError(f"PYSTANFLDCRF_PORTABLE must be 1/0 (true/false, yes/no, on/off), "
                     f"got {value!r}")


def arch_flags() -> tuple[str, ...]:
    """Code-generation flags for this CPU: ``-march=native`` (AVX2/AVX-512 and FMA where
    the CPU has them), or none with PYSTANFLDCRF_PORTABLE=1."""
    return () if portable() else NATIVE_FLAGS


@functools.cache
def _cpu_identity_for(flags: tuple[str, ...]) -> str:
    fields = [platform.machine()]
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for name in ("vendor_id", "cpu family", "model", "model name", "flags", "Features",
                 "CPU implementer", "CPU part"):
        match = re.search(rf"^{name}\s*:\s*(.*)$", text, re.MULTILINE)
        if match:
            fields.append(f"{name}={match.group(1).strip()}")
    if flags:   # what the compiler makes of -march=native here (the ISA it targets)
        try:
            proc = subprocess.run(["g++", *flags, "-Q", "--help=target"], capture_output=True,
                                  text=True, timeout=60)
            fields.append(proc.stdout)
        except (OSError, subprocess.SubprocessError):
            fields.append("g++ --help=target failed")
    return hashlib.sha256("\n".join(fields).encode()).hexdigest()[:16]


def cpu_identity() -> str:
    """A hash of this host's CPU type (architecture, vendor, family, model, feature flags
    and the ISA g++ targets with the code-generation flags in use). Builds made with
    -march=native carry it in their cache key, so a binary is never reused on another
    CPU type (a cache on a shared file system holds one build per CPU type)."""
    return _cpu_identity_for(arch_flags())


def _cxxflags(threads: bool) -> tuple[str, ...]:
    flags = (*CXXFLAGS, *arch_flags())
    return (*flags, "-DSTAN_THREADS") if threads else flags


def _flags_key(threads: bool) -> str:
    """The compiler flags as they enter a cache key: the flags themselves and, when they
    target this CPU (-march=native), its identity."""
    flags = " ".join(_cxxflags(threads))
    return f"{flags}|cpu={cpu_identity()}" if arch_flags() else flags


def _frontend_key(threads: bool = False, *, wheel: StanWheel | None = None) -> str:
    wheel = wheel or _wheel()
    h = hashlib.sha256()
    h.update(_frontend_source().read_bytes())
    h.update(_flags_key(threads).encode())
    h.update(wheel.httpstan_version.encode())   # one Stan version per httpstan release
    h.update(_BUILD_LAYOUT.encode())
    return h.hexdigest()[:16]


def _frontend_object(threads: bool = False, *, wheel: StanWheel | None = None) -> Path:
    tag = "-threads" if threads else ""
    return (cache_dir() / "frontend"
            / f"cmdstan_frontend{tag}-{_frontend_key(threads, wheel=wheel)}.o")


def info(stan_version: str | None = None) -> ToolchainInfo:
    """Which toolchain :func:`compile` uses, the Stan version, and the cache folder.

    ``stan_version``: the wheel toolchain's version to describe (default: the one
    :func:`compile` picks, see :func:`pystanfldcrf.stan_wheels.select`)."""
    real = _real_cmdstan()
    if real is not None:
        version = _cmdstan_version(real)
        return ToolchainInfo("cmdstan", version or "unknown", cache_dir(), cmdstan_path=real,
                             cmdstan_version=version)
    wheel = _wheel(stan_version, install_missing=False)   # describing never downloads
    flags = arch_flags()
    code = (f"{' '.join(flags)} (CPU {cpu_identity()})" if flags
            else "portable (PYSTANFLDCRF_PORTABLE=1)")
    return ToolchainInfo("httpstan-wheel", wheel.stan_version, cache_dir(),
                         httpstan_dir=wheel.root,
                         frontend_built=_frontend_object(wheel=wheel).exists(),
                         code_generation=code,
                         available=tuple(w.describe() for w in stan_wheels.available()))


# ----------------------------------------------------------------------------- building


def _run(cmd: list[str], what: str, cwd: Path | None = None) -> None:
    log.debug("running %s", " ".join(cmd))
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        output = (proc.stderr + proc.stdout).strip()
        raise StanCompileError(f"{what} failed (exit {proc.returncode}):\n{output}")


@contextlib.contextmanager
def _compile_slot() -> Iterator[None]:
    """Hold one of PYSTANFLDCRF_COMPILE_SLOTS (default 2) machine-wide g++ slots.

    A Stan model's C++ takes 1.3-3.4 GB and both cores' worth of time; parallel jobs
    (nested CV workers, test runs side by side) otherwise start many at once."""
    try:
        n = max(1, int(os.environ.get("PYSTANFLDCRF_COMPILE_SLOTS", "2")))
    except ValueError as err:
        raise ValueError("PYSTANFLDCRF_COMPILE_SLOTS must be a positive integer") from err
    folder = cache_dir() / "locks"
    folder.mkdir(parents=True, exist_ok=True)
    waited = False
    while True:
        for i in range(n):
            lock = FileLock(str(folder / f"compile-slot-{i}.lock"))
            try:
                lock.acquire(timeout=0)
            except Timeout:
                continue
            try:
                yield
            finally:
                lock.release()
            return
        if not waited:
            log.info("Waiting for a free compile slot (%d in use)", n)
            waited = True
        time.sleep(0.5)


def _atomic_publish(tmp: Path, final: Path) -> None:
    """Move a finished file or folder into place; a concurrent winner is kept."""
    try:
        os.replace(tmp, final) if tmp.is_file() else os.rename(tmp, final)
    except OSError:
        if not final.exists():
            raise
        shutil.rmtree(tmp, ignore_errors=True) if tmp.is_dir() else tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _staged(final: Path, stem: str, *, member: str | None = None,
            replace: bool = False) -> Iterator[Path]:
    """A fresh hidden folder beside ``final`` to build in. When the block succeeds the
    folder (or its file ``member``) is published as ``final`` (an existing ``final``
    removed first when ``replace``); the folder is removed either way."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{stem}-", dir=final.parent))
    try:
        yield tmp
        if replace and final.exists():
            shutil.rmtree(final)
        _atomic_publish(tmp / member if member else tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _compiled(stan_file: Path, exe: Path, source: Path, start: float) -> BuildResult:
    """The BuildResult of a fresh compile (logged with its time)."""
    seconds = time.perf_counter() - start
    log.info("%s compiled in %.1f s", stan_file.name, seconds)
    return BuildResult(exe, source, True, seconds)


def build_frontend(*, force: bool = False, threads: bool = False,
                   stan_version: str | None = None) -> Path:
    """Compile the CmdStan-compatible front end once per Stan version; returns its object
    file. ``stan_version``: see :func:`build`."""
    wheel = _wheel(stan_version)
    obj = _frontend_object(threads, wheel=wheel)
    if obj.exists() and not force:
        return obj
    obj.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(obj) + ".lock"):
        if obj.exists() and not force:
            return obj
        hdir = wheel.root
        log.info("Compiling the Stan %s front end once (about a minute)...",
                 wheel.stan_version)
        start = time.perf_counter()
        with atomic_path(obj) as tmp, _compile_slot():
            _run(["g++", *_cxxflags(threads), f"-I{hdir / 'include'}", "-c",
                  str(_frontend_source()),
                  "-o", str(tmp)], "compiling the C++ front end")
        log.info("Front end compiled in %.1f s", time.perf_counter() - start)
    return obj


def _included_files(stan_file: Path, include_paths: list[Path]) -> list[Path]:
    """Every file reached through #include, in a stable order."""
    seen: list[Path] = []
    stack = [stan_file]
    while stack:
        text = stack.pop().read_text()
        for name in _INCLUDE_RE.findall(text):
            for folder in [stan_file.parent, *include_paths]:
                candidate = (folder / name).resolve()
                if candidate.exists():
                    if candidate not in seen:
                        seen.append(candidate)
                        stack.append(candidate)
                    break
            else:
                raise StanCompileError(f"{stan_file}: included file not found: {name}")
    return seen


def _model_key(stan_file: Path, includes: list[Path], threads: bool = False, *,
               wheel: StanWheel | None = None) -> str:
    """Hash of what the model's object file depends on (not the front end)."""
    wheel = wheel or _wheel()
    h = hashlib.sha256()
    for path in [stan_file, *includes]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(wheel.httpstan_version.encode())   # one Stan version per httpstan release
    h.update(_flags_key(threads).encode())
    h.update(_BUILD_LAYOUT.encode())
    return h.hexdigest()[:16]


def _build_key(stan_file: Path, includes: list[Path], threads: bool = False, *,
               wheel: StanWheel | None = None) -> str:
    """Hash of the executable: the model object, the front end and the link flags."""
    wheel = wheel or _wheel()
    h = hashlib.sha256()
    h.update(_model_key(stan_file, includes, threads, wheel=wheel).encode())
    h.update(_frontend_key(threads, wheel=wheel).encode())
    h.update(" ".join((*LIBS, *_RUNPATH, _LINK_LAYOUT)).encode())
    return h.hexdigest()[:16]


def _copy_shared_libraries(lib_dir: Path, dest: Path) -> None:
    """Copy the run-time libraries (SHARED_LIBRARIES) next to an executable linked with
    runpath $ORIGIN, so the build does not depend on the folder it was linked from."""
    for name in SHARED_LIBRARIES:
        src = lib_dir / name
        if not src.exists():
            raise StanCompileError(f"{src} not found: the httpstan wheel's lib folder "
                                   "should ship it (reinstall httpstan)")
        shutil.copy2(src, dest / name)


def _model_object_path(path: Path, includes: list[Path], threads: bool, *,
                       wheel: StanWheel | None = None) -> Path:
    tag = "-threads" if threads else ""
    key = _model_key(path, includes, threads, wheel=wheel)
    return cache_dir() / "objects" / f"{path.stem}{tag}-{key}.o"


def _model_object(path: Path, includes: list[Path], incs: list[Path], wheel: StanWheel,
                  threads: bool, header: Path | None = None) -> Path:
    """stanc + g++ for one model, cached apart from the executable so that a new
    front end only costs a link."""
    obj = _model_object_path(path, includes, threads, wheel=wheel)
    if obj.exists():
        return obj
    obj.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(obj) + ".lock"):
        if obj.exists():
            return obj
        hdir = wheel.root
        with _staged(obj, path.stem, member="model.o") as tmp:
            log.info("Compiling Stan program %s with Stan %s (first time for this source: "
                     "~30-60 s)", path.name, wheel.stan_version)
            hpp = tmp / f"{path.stem}.hpp"
            stanc = [str(hdir / "stanc"), f"--o={hpp}",
                     *(f"--include-paths={p}" for p in [path.parent, *incs])]
            if header is not None:
                stanc.append("--allow-undefined")
            _run([*stanc, str(path)], f"stanc on {path}")
            pre = ["-include", str(header)] if header is not None else []
            with _compile_slot():
                _run(["g++", *_cxxflags(threads), f"-I{hdir / 'include'}", *pre, "-x", "c++",
                      "-c", str(hpp),
                      "-o", str(tmp / "model.o")], f"compiling the C++ of {path.name}")
    return obj


def user_header_of(stan_file: str | os.PathLike[str],
                   user_header: str | os.PathLike[str] | None = None) -> Path | None:
    """The C++ user header of a program: ``user_header`` if given, else the file named by
    a ``// user_header: FILE`` line of the program (relative to it), else None."""
    path = Path(stan_file)
    if user_header is None:
        match = _USER_HEADER_RE.search(path.read_text())
        if match is None:
            return None
        user_header = path.parent / match.group(1)
    header = Path(user_header).expanduser().resolve()
    if not header.is_file():
        raise FileNotFoundError(f"{path.name}: user header not found: {header}")
    if header.name == f"{path.stem}.hpp":
        raise ValueError(f"{path.name}: the user header may not be named {header.name}: "
                         "CmdStan writes the program's own C++ to that file")
    return header


def _check_stan_file(stan_file: str | os.PathLike[str]) -> Path:
    path = Path(stan_file).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"Stan file not found: {path}")
    if path.suffix != ".stan" or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", path.stem):
        raise ValueError(f"Stan file name must be NAME.stan with NAME a letter followed by "
                         f"letters, digits or '_': {path}")
    return path.resolve()


def build(stan_file: str | os.PathLike[str], *, force: bool = False,
          include_paths: list[str | os.PathLike[str]] | None = None,
          threads: bool = False,
          user_header: str | os.PathLike[str] | None = None,
          stan_version: str | None = None) -> BuildResult:
    """Build (or find in the cache) the executable of a Stan program with the wheel toolchain.

    ``threads=True`` builds with STAN_THREADS: ``reduce_sum`` then runs in parallel on
    ``STAN_NUM_THREADS`` threads (cmdstanpy sets it from ``threads_per_chain``).
    ``user_header``: C++ definitions of functions the program declares without a body
    (default: the program's ``// user_header: FILE`` line, if any).
    ``stan_version``: the Stan version to build with (``"2.39"``; default
    $PYSTANFLDCRF_STAN_VERSION, else the newest available, see
    :func:`pystanfldcrf.stan_wheels.select`).
    """
    start = time.perf_counter()
    wheel = _wheel(stan_version)
    path = _check_stan_file(stan_file)
    incs = [Path(p).resolve() for p in include_paths or []]
    header = user_header_of(path, user_header)
    includes = _included_files(path, incs) + ([header] if header is not None else [])
    key = _build_key(path, includes, threads, wheel=wheel)
    tag = "-threads" if threads else ""
    final = cache_dir() / "models" / f"{path.stem}{tag}-{key}"
    exe = final / path.stem
    if exe.exists() and not force:
        return BuildResult(exe, path, False, time.perf_counter() - start)
    final.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(final) + ".lock"):
        if exe.exists() and not force:
            log.info("%s: reusing the build of another process", path.name)
            return BuildResult(exe, path, False, time.perf_counter() - start)
        if force:
            _model_object_path(path, includes, threads, wheel=wheel).unlink(missing_ok=True)
        obj = _model_object(path, includes, incs, wheel, threads, header)
        frontend = build_frontend(threads=threads, stan_version=wheel.stan_version)
        hdir = wheel.root
        with _staged(final, path.stem, replace=force) as tmp:
            _run(["g++", "-O3", "-pthread", str(frontend), str(obj), "-o",
                  str(tmp / path.stem), f"-L{hdir / 'lib'}", *LIBS, *_RUNPATH],
                  f"linking {path.name}")
            _copy_shared_libraries(hdir / "lib", tmp)
            shutil.copy2(path, tmp / path.name)
    return _compiled(path, exe, path, start)


def _include_name(inc: Path, folders: list[Path]) -> Path:
    """The name an #include reaches ``inc`` by (relative to the first folder holding it)."""
    for folder in folders:
        try:
            return inc.relative_to(folder.resolve())
        except ValueError:
            continue
    return Path(inc.name)


def _cmdstan_key(stan_file: Path, includes: list[Path], home: Path, threads: bool) -> str:
    """Hash of a CmdStan build: sources, includes, the CmdStan installation and flags."""
    h = hashlib.sha256()
    for path in [stan_file, *includes]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(f"{home.resolve()}|{_cmdstan_version(home)}|threads={threads}".encode())
    # CmdStan's own flags (its make/local) may target the CPU: never reuse across CPU types
    h.update(_cpu_identity_for(()).encode())
    h.update(_BUILD_LAYOUT.encode())
    return h.hexdigest()[:16]


def _cmdstan_options(folder: Path, has_includes: bool, threads: bool,
                     header: Path | None = None) -> dict:
    kwargs: dict = {}
    if has_includes:
        kwargs["stanc_options"] = {"include-paths": [str(folder)]}
    if header is not None:   # cmdstanpy adds stanc's --allow-undefined
        kwargs["user_header"] = str(header)
    if threads:
        kwargs["cpp_options"] = {"STAN_THREADS": "TRUE"}
    return kwargs


def _copied_header(folder: Path, header: Path | None, path: Path, incs: list[Path]
                   ) -> Path | None:
    """Where the user header sits in a copied build folder (None without one)."""
    if header is None:
        return None
    return folder / _include_name(header, [path.parent, *incs])


def build_cmdstan(stan_file: str | os.PathLike[str], *, force: bool = False,
                  include_paths: list[str | os.PathLike[str]] | None = None,
                  threads: bool = False,
                  user_header: str | os.PathLike[str] | None = None) -> BuildResult:
    """Build (or find in the cache) a program with the real CmdStan that cmdstanpy finds.

    The program and its includes are copied into ``cache_dir()/cmdstan/NAME[-threads]-KEY/``
    (a temporary folder renamed into place under a file lock, as :func:`build` does) and
    compiled there by cmdstanpy, so nothing is written beside the original program."""
    start = time.perf_counter()
    home = _real_cmdstan()
    if home is None:
        raise RuntimeError("no CmdStan installation found (cmdstanpy.cmdstan_path() fails)")
    path = _check_stan_file(stan_file)
    incs = [Path(p).resolve() for p in include_paths or []]
    header = user_header_of(path, user_header)
    includes = _included_files(path, incs) + ([header] if header is not None else [])
    tag = "-threads" if threads else ""
    key = _cmdstan_key(path, includes, home, threads)
    final = cache_dir() / "cmdstan" / f"{path.stem}{tag}-{key}"
    exe = final / path.stem
    if exe.exists() and not force:
        return BuildResult(exe, final / path.name, False, time.perf_counter() - start)
    final.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(final) + ".lock"):
        if exe.exists() and not force:
            log.info("%s: reusing the build of another process", path.name)
            return BuildResult(exe, final / path.name, False, time.perf_counter() - start)
        with _staged(final, path.stem, replace=force) as tmp:
            shutil.copy2(path, tmp / path.name)
            for inc in includes:
                target = tmp / _include_name(inc, [path.parent, *incs])
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(inc, target)
            log.info("Compiling Stan program %s with CmdStan %s", path.name, home)
            try:
                with _compile_slot():
                    cmdstanpy.CmdStanModel(stan_file=str(tmp / path.name), force_compile=True,
                                           **_cmdstan_options(
                                               tmp, bool(includes), threads,
                                               _copied_header(tmp, header, path, incs)))
            except (ValueError, RuntimeError) as exc:
                raise StanCompileError(f"CmdStan ({home}) failed to compile {path}:\n{exc}"
                                       ) from None
            if not (tmp / path.stem).exists():
                raise StanCompileError(f"CmdStan ({home}) reported success for {path} but "
                                       f"wrote no executable")
    return _compiled(path, exe, final / path.name, start)


@contextlib.contextmanager
def quiet_cmdstanpy() -> Iterator[None]:
    """Hold back cmdstanpy's INFO lines (its CmdStan search, version checks and "Chain [1]
    start/done processing", several per fit) during a library call: its logger is raised
    to WARNING for the call, so its warnings and errors still show. With pystanfldcrf's
    own logger at DEBUG (``pystanfldcrf -vv``) nothing is held back."""
    logger = logging.getLogger("cmdstanpy")
    if logger.level >= logging.WARNING or log.isEnabledFor(logging.DEBUG):
        yield
        return
    old = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(old)


def pending_builds(stan_files: list[str | os.PathLike[str]]) -> list[Path]:
    """The programs of ``stan_files`` (no includes, default threads) that :func:`build`
    would still have to compile: none are cached yet. Empty with a real CmdStan (whose
    builds cmdstanpy manages) or without httpstan."""
    if _real_cmdstan() is not None or importlib.util.find_spec("httpstan") is None:
        return []
    out = []
    for f in stan_files:
        path = _check_stan_file(f)
        header = user_header_of(path, None)
        includes = _included_files(path, []) + ([header] if header is not None else [])
        final = cache_dir() / "models" / f"{path.stem}-{_build_key(path, includes, False)}"
        if not (final / path.stem).exists():
            out.append(path)
    return out


def compile(stan_file: str | os.PathLike[str], *, force: bool = False,  # noqa: A001
            include_paths: list[str | os.PathLike[str]] | None = None,
            threads: bool = False,
            user_header: str | os.PathLike[str] | None = None,
            stan_version: str | None = None) -> cmdstanpy.CmdStanModel:
    """A :class:`cmdstanpy.CmdStanModel` for a Stan program, compiled if needed.

    Uses cmdstanpy's own compilation, on a copy in the cache folder, when a real CmdStan
    is installed (:func:`build_cmdstan`); otherwise builds (or reuses from the cache) an
    executable with the httpstan wheel (:func:`build`). Either way the executable lives in
    :func:`cache_dir`.

    Parameters
    ----------
    stan_file : str or path-like
        The Stan program.
    force : bool, default False
        Rebuild even when the cache holds an executable for the same inputs.
    include_paths : list of str or path-like, optional
        Folders searched by the program's ``#include`` lines.
    threads : bool, default False
        Build with STAN_THREADS (parallel ``reduce_sum``); threaded and default builds
        have different executables.
    user_header : str or path-like, optional
        A C++ header defining the program's undefined functions (see :func:`build`;
        cmdstanpy's ``user_header`` with a real CmdStan).
    stan_version : str, optional
        The wheel toolchain's Stan version (``"2.35"``, ``"2.39"``; default
        $PYSTANFLDCRF_STAN_VERSION, else the newest installed, see
        :func:`pystanfldcrf.stan_wheels.select`). A real CmdStan is its own version.

    Returns
    -------
    cmdstanpy.CmdStanModel
        The model, its ``exe_file`` in the cache.

    Raises
    ------
    FileNotFoundError
        When the Stan file (or the user header) does not exist.
    StanCompileError
        When stanc or the C++ compiler fails (with their messages).
    RuntimeError
        When httpstan (the offline toolchain) is not installed, or the Stan version
        asked for is not one the installed cmdstanpy runs.
    """
    with quiet_cmdstanpy():
        return _compile(stan_file, force=force, include_paths=include_paths,
                        threads=threads, user_header=user_header, stan_version=stan_version)


def _compile(stan_file: str | os.PathLike[str], *, force: bool,
             include_paths: list[str | os.PathLike[str]] | None, threads: bool,
             user_header: str | os.PathLike[str] | None,
             stan_version: str | None = None) -> cmdstanpy.CmdStanModel:
    if _real_cmdstan() is not None:
        result = build_cmdstan(stan_file, force=force, include_paths=include_paths,
                               threads=threads, user_header=user_header)
        folder = result.stan_file.parent
        has_includes = "#include" in result.stan_file.read_text()
        header = user_header_of(result.stan_file, None if user_header is None
                                else folder / Path(user_header).name)
        return cmdstanpy.CmdStanModel(stan_file=str(result.stan_file),
                                      exe_file=str(result.exe_file),
                                      **_cmdstan_options(folder, has_includes, threads,
                                                         header))
    result = build(stan_file, force=force, include_paths=include_paths, threads=threads,
                   user_header=user_header, stan_version=stan_version)
    return cmdstanpy_compat.model_of_executable(result.exe_file, result.stan_file)
