"""C++ user headers (stanc --allow-undefined + -include, cmdstanpy's user_header): the
mechanism of stan/fldcrf_likelihood.hpp, with the wheel toolchain and with a CmdStan
installation (tests/fake_cmdstan.py imitates one for cmdstanpy)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from fake_cmdstan import calls, make_fake_cmdstan

from pystanfldcrf import toolchain

pytestmark = pytest.mark.compiler

EXAMPLE = toolchain.stan_dir() / "examples" / "normal_mean.stan"

HEADER = textwrap.dedent("""
    #include <stan/math.hpp>
    #include <ostream>
    template <typename T>
    stan::return_type_t<T> neg_half_square(const T& x, std::ostream* pstream__) {
      const double v = stan::math::value_of(x);
      if constexpr (stan::is_var<T>::value) {
        return stan::math::make_callback_var(-0.5 * v * v, [x, v](auto& vi) mutable {
          x.adj() += vi.adj() * (-v);
        });
      } else {
        return -0.5 * v * v;
      }
    }
""")


def _program(folder: Path) -> Path:
    prog = folder / "ext_square.stan"
    prog.write_text("// user_header: ext_square_functions.hpp\n"
                    "functions { real neg_half_square(real x); }\n"
                    "parameters { real x; }\nmodel { target += neg_half_square(x); }\n")
    # not ext_square.hpp: CmdStan writes the model's own C++ to NAME.hpp beside NAME.stan
    (folder / "ext_square_functions.hpp").write_text(HEADER)
    return prog


def test_user_header_is_found_from_the_program_and_hashed(tmp_path):
    prog = tmp_path / "ext.stan"
    prog.write_text("// user_header: ext_functions.hpp\nfunctions { real f(real x); }\n"
                    "parameters { real x; }\nmodel { target += f(x); }\n")
    with pytest.raises(FileNotFoundError, match="user header not found"):
        toolchain.user_header_of(prog)
    clash = tmp_path / "ext.hpp"
    clash.write_text("// the name CmdStan gives the model's C++\n")
    with pytest.raises(ValueError, match="may not be named ext.hpp"):
        toolchain.user_header_of(prog, clash)
    header = tmp_path / "ext_functions.hpp"
    header.write_text("// v1\n")
    assert toolchain.user_header_of(prog) == header.resolve()
    other = tmp_path / "other.hpp"
    other.write_text("// v2\n")
    assert toolchain.user_header_of(prog, other) == other.resolve()
    assert toolchain.user_header_of(EXAMPLE) is None
    key1 = toolchain._build_key(prog, [header])
    header.write_text("// v1, changed\n")
    assert toolchain._build_key(prog, [header]) != key1


def test_user_header_program_compiles_and_runs(tmp_path):
    """A Stan function defined in C++ with its own gradient gives the right density and
    gradient through cmdstanpy (wheel toolchain)."""
    model = toolchain.compile(_program(tmp_path))
    df = model.log_prob({"x": 1.5}, data={}, jacobian=False)
    assert float(df["lp__"].iloc[0]) == pytest.approx(-1.125)
    assert float(df.iloc[0, 1]) == pytest.approx(-1.5)


def test_user_header_with_a_cmdstan_installation(tmp_path, monkeypatch):
    """With CmdStan, the header is copied beside the program into the cache and handed to
    cmdstanpy as user_header; the executable works the same."""
    home = make_fake_cmdstan(tmp_path / "cmdstan-2.36.0", wheel_cache=toolchain.cache_dir())
    monkeypatch.setenv("CMDSTAN", str(home))
    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path / "new-cache"))
    src = tmp_path / "src"
    src.mkdir()
    model = toolchain.compile(_program(src))
    assert model.user_header.endswith("ext_square_functions.hpp")
    assert Path(model.user_header).is_relative_to(tmp_path / "new-cache")
    assert len(calls(home)) == 1
    df = model.log_prob({"x": -2.0}, data={}, jacobian=False)
    assert float(df["lp__"].iloc[0]) == pytest.approx(-2.0)
    assert float(df.iloc[0, 1]) == pytest.approx(2.0)
