"""Code generation of the wheel toolchain: -march=native by default, portable on request,
and a build cache that never hands a binary to another CPU type."""

from __future__ import annotations

import subprocess

import pytest

from pystanfldcrf import toolchain

EXAMPLE = toolchain.stan_dir() / "examples" / "normal_mean.stan"


def test_native_by_default_and_portable_on_request(monkeypatch):
    monkeypatch.delenv("PYSTANFLDCRF_PORTABLE", raising=False)
    assert not toolchain.portable()
    assert "-march=native" in toolchain._cxxflags(False)
    assert "-march=native" in toolchain._cxxflags(True)
    assert "-march=native" in toolchain.info().code_generation
    for value in ("1", "true", "YES", "on"):
        monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", value)
        assert toolchain.portable()
        assert not any(f.startswith("-march") for f in toolchain._cxxflags(False))
        assert toolchain.info().code_generation.startswith("portable")
    for value in ("0", "false", "no", "off", ""):
        monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", value)
        assert not toolchain.portable()


def test_bad_portable_value_is_an_error_naming_the_variable(monkeypatch):
    monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", "maybe")
    with pytest.raises(ValueError, match="PYSTANFLDCRF_PORTABLE.*maybe"):
        toolchain.portable()


def test_cache_key_differs_with_and_without_native(monkeypatch):
    includes = toolchain._included_files(EXAMPLE, [])
    monkeypatch.delenv("PYSTANFLDCRF_PORTABLE", raising=False)
    native = (toolchain._build_key(EXAMPLE, includes), toolchain._frontend_key(),
              toolchain._model_key(EXAMPLE, includes))
    monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", "1")
    portable = (toolchain._build_key(EXAMPLE, includes), toolchain._frontend_key(),
                toolchain._model_key(EXAMPLE, includes))
    assert all(a != b for a, b in zip(native, portable, strict=True))
    monkeypatch.delenv("PYSTANFLDCRF_PORTABLE")
    assert toolchain._build_key(EXAMPLE, includes) == native[0]   # deterministic


def test_native_key_depends_on_the_cpu_and_portable_key_does_not(monkeypatch):
    includes = toolchain._included_files(EXAMPLE, [])
    keys = {}
    for mode in ("native", "portable"):
        if mode == "portable":
            monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", "1")
        else:
            monkeypatch.delenv("PYSTANFLDCRF_PORTABLE", raising=False)
        for cpu in ("cpu-a", "cpu-b"):
            monkeypatch.setattr(toolchain, "cpu_identity", lambda cpu=cpu: cpu)
            keys[mode, cpu] = (toolchain._build_key(EXAMPLE, includes),
                               toolchain._frontend_key())
    assert keys["native", "cpu-a"][0] != keys["native", "cpu-b"][0]
    assert keys["native", "cpu-a"][1] != keys["native", "cpu-b"][1]
    assert keys["portable", "cpu-a"] == keys["portable", "cpu-b"]


def test_cpu_identity_reflects_what_native_targets(monkeypatch):
    monkeypatch.delenv("PYSTANFLDCRF_PORTABLE", raising=False)
    ident = toolchain.cpu_identity()
    assert len(ident) == 16 and ident == toolchain.cpu_identity()
    # another -march target is another identity: the g++ ISA resolution is part of it
    assert toolchain._cpu_identity_for(("-march=x86-64",)) != ident
    out = subprocess.run(["g++", "-march=native", "-Q", "--help=target"], capture_output=True,
                         text=True).stdout
    assert "-march=" in out


@pytest.mark.compiler
def test_native_and_portable_builds_are_separate_and_agree(monkeypatch, tmp_path):
    data = {"N": 3, "y": [0.5, 1.5, 1.0], "sigma": 1.0, "mu0": 0.0, "tau": 2.0}
    monkeypatch.delenv("PYSTANFLDCRF_PORTABLE", raising=False)
    native = toolchain.build(EXAMPLE)
    monkeypatch.setenv("PYSTANFLDCRF_PORTABLE", "1")
    portable = toolchain.build(EXAMPLE)
    assert native.exe_file != portable.exe_file
    assert native.exe_file.exists() and portable.exe_file.exists()
    from pystanfldcrf import cmdstanpy_compat
    fits = [cmdstanpy_compat.model_of_executable(r.exe_file, r.stan_file)
            .optimize(data=data, seed=1, sig_figs=12, output_dir=str(tmp_path / str(i)))
            for i, r in enumerate((native, portable))]
    a, b = (f.optimized_params_dict for f in fits)
    assert a["mu"] == pytest.approx(b["mu"], rel=1e-9)
    assert a["lp__"] == pytest.approx(b["lp__"], rel=1e-9)
