import jax
import pytest
from mujoco import mjx

from mjx_quad import rollout, xla

from conftest import TINY


def test_cpu_programs_compile_without_ynnpack_fusions(monkeypatch):
    """MJX's solver compiles to YNNPACK fusions under XLA's CPU defaults (slow for its small
    reductions); `xla.jit` compiles it without them."""
    mx = rollout.make_mjx_model(TINY)
    d = mjx.make_data(mx)
    step = lambda d: mjx.step(mx, d)
    assert "ynn_fusion" not in xla.jit(step).lower(d).compile().as_text()
    if xla.options():                    # this jaxlib has the option
        assert xla.options() == {"xla_cpu_experimental_ynn_fusion_type": ""}
        assert "ynn_fusion" in jax.jit(step).lower(d).compile().as_text()
    monkeypatch.setenv(xla.YNN_ENV, "1")
    assert xla.options() == {}


def test_jit_as_bare_and_configured_decorator():
    @xla.jit
    def f(x):
        return x + 1

    @xla.jit(static_argnums=1)
    def g(x, n):
        return x * n

    assert float(f(1.0)) == 2.0 and float(g(2.0, 3)) == 6.0


def test_extra_options_reach_the_programs_jit_makes_inside():
    """`extra_options` adds compile options to programs wrapped inside it, and only there."""
    with xla.extra_options(xla_bogus_option_for_a_test="1"):
        f = xla.jit(lambda x: x + 1)
    g = xla.jit(lambda x: x + 1)
    with pytest.raises(Exception, match="xla_bogus_option_for_a_test"):   # XLA refuses it
        f.lower(1.0).compile()
    assert float(g(1.0)) == 2.0


@pytest.mark.xla_opt
def test_an_xla_opt_test_runs_at_llvms_default_optimisation():
    """(tests/conftest.py) Under the suite's -O0 a marked test runs in a process without it."""
    import os
    from conftest import NO_LLVM_OPT
    assert NO_LLVM_OPT not in os.environ.get("XLA_FLAGS", "").split()
    assert os.environ.get("MJX_QUAD_TEST_XLA") in ("opt", "defaults", None)
