"""The small-loop option of XLA's CPU compiler that ``import freehorizon`` sets (freehorizon._xla).

Facts checked: the flag string is merged, never duplicated or overriding the user's value; in a
fresh process the option makes the backward pass one kernel (XLA marks a hoisted loop
``xla_cpu_small_call``) and the opt-out leaves XLA's per-operation kernels; and both ways the
solver computes the same plans, to round-off.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from freehorizon import _xla

_CHILD = r"""
import json, sys
import freehorizon as fh
import jax, jax.numpy as jnp
from freehorizon import ilqr
from freehorizon.systems import make
p = make("unicycle")
T = 50
b = ilqr.JaxBackend(p.dynamics, p.running_cost, p.terminal_cost, T, second_order=False)
r = b.rollout(jnp.asarray(p.x0), jnp.zeros((T, 2)), jnp.asarray(T), jnp.asarray(1.0))
D = b.derivatives(r.xs, r.us, jnp.asarray(T))
text = ilqr.backward_pass.lower(D, 0.0, jnp.asarray(1.0), jnp.asarray(T)).compile().as_text()
u = fh.solve(p, 200)
car = fh.solve(make("car-case1"), 30)
print(json.dumps({"small_loops": fh.small_loops(), "hoisted": "xla_cpu_small_call" in text,
                  "unicycle": [u.total_cost, u.iterations, u.us.tolist()], "car": [car.total_cost, car.iterations, car.us.tolist()]}))
"""


def _child(opt_out: bool) -> dict:
    env = dict(os.environ, XLA_FLAGS="")  # this process's XLA_FLAGS holds the option already
    env.pop(_xla.OPT_OUT, None)
    if opt_out:
        env[_xla.OPT_OUT] = "0"
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_option_is_added_merged_and_never_overrides():
    key = _xla.OPTION
    assert _xla.with_small_loops("") == f"--xla_backend_extra_options={key}={_xla.SMALL_LOOP_BYTES}"
    assert _xla.with_small_loops("--xla_cpu_multi_thread_eigen=false", 64) == (
        f"--xla_cpu_multi_thread_eigen=false --xla_backend_extra_options={key}=64"
    )
    merged = _xla.with_small_loops("--a=1 --xla_backend_extra_options=foo=2 --b=3", 64)
    assert merged == f"--a=1 --xla_backend_extra_options=foo=2,{key}=64 --b=3"
    mine = f"--xla_backend_extra_options={key}=123"
    assert _xla.with_small_loops(mine) == mine  # the user's value is kept


@pytest.fixture(scope="module")
def children():
    return _child(opt_out=False), _child(opt_out=True)


def test_the_option_makes_the_sweep_one_kernel_and_the_opt_out_does_not(children):
    on, off = children
    assert on["small_loops"] and on["hoisted"]
    assert not off["small_loops"] and not off["hoisted"]


def test_both_ways_compute_the_same_plans(children):
    on, off = children
    for name in ("unicycle", "car"):
        (J1, it1, us1), (J2, it2, us2) = on[name], off[name]
        assert it1 == it2
        # the same iterations (asserted above) in two XLA loop lowerings: only the order of float
        # operations differs, carried through the iterations; the plan's rounding is ~sqrt of J's
        assert abs(J1 - J2) <= 1e-12 * abs(J2)
        assert max(abs(a - b) for r1, r2 in zip(us1, us2) for a, b in zip(r1, r2)) < 1e-9


def test_jax_started_first_gives_one_warning_naming_the_fix():
    code = (
        "import warnings, jax.numpy as jnp\n"
        "jnp.ones(2).block_until_ready()\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    import freehorizon as fh\n"
        "print(fh.small_loops(), [str(x.message) for x in w if x.category.__name__ == 'SmallLoopsWarning'])\n"
    )
    env = dict(os.environ, XLA_FLAGS="")
    env.pop(_xla.OPT_OUT, None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("False [")
    assert "Import freehorizon before using JAX" in out.stdout and _xla.OPTION in out.stdout
