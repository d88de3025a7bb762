"""Which Stan versions the offline toolchain can build with, and installing more.

The wheel toolchain compiles against the C++ parts of an ``httpstan`` wheel: ``stanc``,
the Stan/Stan Math headers (``include/``) and libtbb (``lib/``). None of them depends on
the Python ABI, so the wheel of any CPython version serves, and several Stan versions can
sit side by side:

- the installed ``httpstan`` package (4.13.0, Stan 2.35, on Python 3.11),
- toolchains installed into ``cache_dir()/toolchains/httpstan-VERSION/`` by
  :func:`install` (``pystanfldcrf toolchain --install 2.39``): ``pip download`` of the
  wheel from the package index, of which only those three parts are kept.

:func:`select` picks one: the version asked for (argument, else the environment variable
``PYSTANFLDCRF_STAN_VERSION``), else the newest one available. cmdstanpy 2 runs only
executables of Stan 2.37 or later; with it the default skips older versions and, when
none is available, installs the newest supported one on first use.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import importlib.util
import json
import logging
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from filelock import FileLock

from pystanfldcrf import cmdstanpy_compat

__all__ = [
    "MIN_STAN_FOR_CMDSTANPY2",
    "WHEELS",
    "StanWheel",
    "available",
    "cache_dir",
    "install",
    "select",
    "toolchains_dir",
]

log = logging.getLogger(__name__)

#: Stan minor version -> the httpstan release that carries it (tested here: both).
WHEELS: dict[str, str] = {"2.35": "4.13.0", "2.39": "4.17.0"}
#: cmdstanpy 2 refuses executables of older Stan versions.
MIN_STAN_FOR_CMDSTANPY2 = (2, 37)
ENV_VERSION = "PYSTANFLDCRF_STAN_VERSION"
# The wheel's Python tag does not matter for the C++ parts; 3.12 has wheels of every
# release in WHEELS.
_WHEEL_PYTHON = "3.12"
_KEEP = ("httpstan/stanc", "httpstan/include/", "httpstan/lib/")
_INFO_FILE = "toolchain.json"


@dataclasses.dataclass(frozen=True)
class StanWheel:
    """The C++ parts of one httpstan wheel: ``root/stanc``, ``root/include``, ``root/lib``."""

    stan_version: str       # "2.39.0", from include/stan/version.hpp
    httpstan_version: str   # "4.17.0"
    root: Path
    origin: str             # "installed package" or "cache"

    @property
    def key(self) -> tuple[int, ...]:
        return _version_tuple(self.stan_version)

    def describe(self) -> str:
        return f"Stan {self.stan_version} (httpstan {self.httpstan_version}, {self.origin}: " \
               f"{self.root})"


def _version_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(p) for p in re.findall(r"\d+", text))


def cache_dir() -> Path:
    """Where builds and toolchains are cached: $PYSTANFLDCRF_CACHE, else
    $XDG_CACHE_HOME/pystanfldcrf (also :func:`pystanfldcrf.toolchain.cache_dir`)."""
    env = os.environ.get("PYSTANFLDCRF_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "pystanfldcrf"


def toolchains_dir() -> Path:
    """Where :func:`install` puts toolchains: ``cache_dir()/toolchains``."""
    return cache_dir() / "toolchains"


def read_stan_version(root: Path) -> str:
    """The Stan version of a toolchain folder (its ``include/stan/version.hpp``)."""
    text = (root / "include" / "stan" / "version.hpp").read_text()
    parts = [re.search(rf"#define STAN_{k} (\d+)", text) for k in ("MAJOR", "MINOR", "PATCH")]
    return ".".join(m.group(1) if m else "?" for m in parts)


def _installed() -> StanWheel | None:
    spec = importlib.util.find_spec("httpstan")
    if spec is None or spec.origin is None:
        return None
    root = Path(spec.origin).parent
    if not (root / "stanc").exists():
        return None
    return StanWheel(read_stan_version(root), importlib.metadata.version("httpstan"), root,
                     "installed package")


def _cached() -> list[StanWheel]:
    folder = toolchains_dir()
    found = []
    for root in sorted(folder.glob("httpstan-*")) if folder.is_dir() else []:
        info = root / _INFO_FILE
        if not info.is_file():   # an unfinished or foreign folder
            continue
        meta = json.loads(info.read_text())
        found.append(StanWheel(meta["stan_version"], meta["httpstan_version"], root, "cache"))
    return found


def available() -> list[StanWheel]:
    """Every toolchain available here, oldest Stan first (one per Stan version; the
    installed package wins over a cached copy of the same version)."""
    by_version: dict[str, StanWheel] = {}
    installed = _installed()
    for wheel in _cached() + ([installed] if installed else []):
        by_version[wheel.stan_version] = wheel
    return sorted(by_version.values(), key=lambda w: w.key)


def _matches(wheel: StanWheel, wanted: str) -> bool:
    want = _version_tuple(wanted)
    return wheel.key[:len(want)] == want


def _httpstan_for(version: str) -> str:
    want = ".".join(str(p) for p in _version_tuple(version)[:2])
    if want not in WHEELS:
        raise ValueError(f"Stan {version} is not one of the supported versions "
                         f"{sorted(WHEELS)} (each comes from an httpstan wheel: {WHEELS})")
    return WHEELS[want]


def _check_cmdstanpy(wheel: StanWheel) -> StanWheel:
    if cmdstanpy_compat.MAJOR >= 2 and wheel.key[:2] < MIN_STAN_FOR_CMDSTANPY2:
        raise RuntimeError(
            f"cmdstanpy {cmdstanpy_compat.VERSION} runs only Stan 2.37 or "
            f"later, but Stan {wheel.stan_version} was asked for: ask for Stan "
            f"{max(WHEELS, key=_version_tuple)} (`pystanfldcrf toolchain --install "
            f"{max(WHEELS, key=_version_tuple)}`) or install cmdstanpy 1.3 "
            "(`pip install 'cmdstanpy>=1.3,<2'`)")
    return wheel


def requested_version() -> str | None:
    """The Stan version named by $PYSTANFLDCRF_STAN_VERSION (None when unset or empty)."""
    value = os.environ.get(ENV_VERSION, "").strip()
    if value and not re.fullmatch(r"\d+\.\d+(\.\d+)?", value):
        raise ValueError(f"{ENV_VERSION} must be a Stan version such as 2.39, got {value!r}")
    return value or None


def select(version: str | None = None, *, install_missing: bool = True) -> StanWheel:
    """The toolchain to build with.

    ``version`` (e.g. ``"2.39"``), else $PYSTANFLDCRF_STAN_VERSION, else the newest
    available version that the installed cmdstanpy runs. A supported version that is
    not available yet is installed (:func:`install`) unless ``install_missing=False``.
    """
    wanted = version or requested_version()
    have = available()
    if wanted is not None:
        for wheel in reversed(have):
            if _matches(wheel, wanted):
                return _check_cmdstanpy(wheel)
        httpstan = _httpstan_for(wanted)
        if not install_missing:
            raise RuntimeError(f"Stan {wanted} is not installed: run `pystanfldcrf toolchain "
                               f"--install {wanted}` (httpstan {httpstan})")
        return _check_cmdstanpy(install(wanted))
    usable = [w for w in have
              if cmdstanpy_compat.MAJOR < 2 or w.key[:2] >= MIN_STAN_FOR_CMDSTANPY2]
    if usable:
        return usable[-1]
    newest = max(WHEELS, key=_version_tuple)
    if not install_missing:
        raise RuntimeError(f"no Stan toolchain that cmdstanpy {cmdstanpy_compat.MAJOR} runs is "
                           f"installed: run `pystanfldcrf toolchain --install {newest}`")
    log.info("cmdstanpy %s needs Stan >= 2.37: installing Stan %s's toolchain once",
             cmdstanpy_compat.VERSION, newest)
    return install(newest)


def _platform_tag() -> str:
    if sys.platform != "linux":
        raise RuntimeError("installing a Stan toolchain from an httpstan wheel is supported on "
                           "Linux only; elsewhere install CmdStan (cmdstanpy.install_cmdstan)")
    return f"manylinux2014_{platform.machine()}"


def _download(httpstan: str, dest: Path) -> Path:
    cmd = [sys.executable, "-m", "pip", "download", f"httpstan=={httpstan}", "--no-deps",
           "--only-binary=:all:", "--python-version", _WHEEL_PYTHON, "--platform",
           _platform_tag(), "--disable-pip-version-check", "-q", "-d", str(dest)]
    log.info("Downloading the httpstan %s wheel (about 35 MB)", httpstan)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wheels = sorted(dest.glob(f"httpstan-{httpstan}-*.whl"))
    if proc.returncode != 0 or not wheels:
        raise RuntimeError(f"could not download httpstan {httpstan} from the package index "
                           f"(`{' '.join(cmd[2:])}`):\n{(proc.stderr + proc.stdout).strip()}")
    return wheels[0]


def _extract(wheel_file: Path, dest: Path) -> None:
    """The wheel's stanc, include/ and lib/ into ``dest`` (stanc made executable)."""
    with zipfile.ZipFile(wheel_file) as zf:
        for member in zf.infolist():
            name = member.filename
            if member.is_dir() or not name.startswith(_KEEP) or ".." in name.split("/"):
                continue
            target = dest / name.removeprefix("httpstan/")
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(member) as src, open(target, "wb") as out:
                shutil.copyfileobj(src, out)
            mode = (member.external_attr >> 16) & 0o777
            if mode:
                target.chmod(mode)
    (dest / "stanc").chmod(0o755)
    for lib in (dest / "lib").glob("*.so*"):
        lib.chmod(0o755)


@functools.cache
def _install_lock(folder: str) -> FileLock:
    return FileLock(folder + ".lock")


def install(version: str, *, force: bool = False) -> StanWheel:
    """Fetch the httpstan wheel of a supported Stan version (``"2.39"``) from the package
    index and keep its C++ parts in ``toolchains_dir()/httpstan-VERSION`` (built in a
    temporary folder renamed into place, under a file lock). Returns the toolchain;
    an installed one is reused unless ``force``."""
    httpstan = _httpstan_for(version)
    final = toolchains_dir() / f"httpstan-{httpstan}"
    final.parent.mkdir(parents=True, exist_ok=True)
    with _install_lock(str(final)):
        if (final / _INFO_FILE).is_file() and not force:
            return next(w for w in _cached() if w.root == final)
        tmp = Path(tempfile.mkdtemp(prefix=f".httpstan-{httpstan}-", dir=final.parent))
        try:
            wheel_file = _download(httpstan, tmp / "download")
            _extract(wheel_file, tmp / "toolchain")
            stan_version = read_stan_version(tmp / "toolchain")
            (tmp / "toolchain" / _INFO_FILE).write_text(json.dumps(
                {"stan_version": stan_version, "httpstan_version": httpstan,
                 "wheel": wheel_file.name}, indent=1) + "\n")
            if final.exists():
                shutil.rmtree(final)
            os.rename(tmp / "toolchain", final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    log.info("Stan %s toolchain installed in %s", stan_version, final)
    return StanWheel(stan_version, httpstan, final, "cache")
