"""What a Problem, Options and the integrators refuse at construction, and what still passes.

Each refused case is a silent wrong answer or a late crash when accepted: a cost sized for
another m broadcasts, an out-of-bounds index is clamped by JAX, a float32 model fails deep in
lax.cond, a negative phi reaches Omega_M trivially, a truthy string turns DDP on, a horizon
whose arrays cannot fit runs out of memory. Every error names the argument in backquotes.
"""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon import _checks
from freehorizon.ilqr.options import MAX_ITER
from freehorizon.ilqr.program import compile_count
from freehorizon.integrators import euler, rk4
from freehorizon.systems.car import car


def shift(x, u):
    """x_next = x + 0.1 * u[0] (every state moved by the one control)."""
    return x + 0.1 * u[0]


def problem(f=shift, c=None, phi=None, n=2, m=1, **kw):
    c = fh.quadratic_running_cost(np.eye(n), np.eye(m), np.zeros(n)) if c is None else c
    phi = fh.quadratic_terminal_cost(np.eye(n), np.zeros(n)) if phi is None else phi
    return fh.Problem(f, c, phi, kw.pop("x0", np.ones(n)), control_dim=m, M=kw.pop("M", 0.1), **kw)


# -- S4: sizes of the costs against n and m
def test_a_control_weight_sized_for_another_m_is_refused():
    """R 2x2 with control_dim = 1: u [1] broadcasts against u_target [2] and is priced twice."""
    c2 = fh.quadratic_running_cost(np.eye(2), np.diag([1.0, 100.0]), np.zeros(2))
    # decimal results of a few exact operations: equal to an ulp (approx: 1e-6)
    assert float(c2(jnp.zeros(2), jnp.ones(1))) == pytest.approx(50.5)  # the broadcast: 0.5 (1 + 100)
    with pytest.raises(ValueError, match="`running_cost`.*`control_dim` = 1"):
        problem(c=c2)
    c1 = fh.quadratic_running_cost(np.eye(2), np.eye(1), np.zeros(2))
    assert float(problem(c=c1).running(np.zeros(2), np.ones(1))) == pytest.approx(0.5)


@pytest.mark.parametrize("which", ["running", "terminal"])
def test_a_state_weight_sized_for_another_n_is_refused(which):
    c = fh.quadratic_running_cost(np.eye(3), np.eye(1), np.zeros(3)) if which == "running" else None
    phi = fh.quadratic_terminal_cost(np.eye(3), np.zeros(3)) if which == "terminal" else None
    with pytest.raises(ValueError, match=f"`{which}_cost` is sized for n = 3.*`x0` has n = 2"):
        problem(c=c, phi=phi)


# -- S4: out-of-bounds indices (JAX clamps them: u[1] with m = 1 reads u[0])
@pytest.mark.parametrize(
    "slot, fn",
    [
        ("dynamics", lambda x, u: x + 0.1 * jnp.stack([u[0], u[1]])),  # u[1] with m = 1
        ("dynamics", lambda x, u: x + 0.1 * x[5] * u[0]),  # x[5] with n = 2
        ("dynamics", lambda x, u: jax.lax.fori_loop(0, 3, lambda i, z: z + 0.01 * x[i] * u[0], x)),  # x[2] in a loop
        ("running_cost", lambda x, u: jnp.sum(x**2) + u[0] ** 2 + u[1] ** 2),
        ("terminal_cost", lambda x: x[0] ** 2 + x[2] ** 2),
        ("terminal_cost", lambda x: x[-3] ** 2),  # -3 is out of bounds for n = 2
    ],
)
def test_an_out_of_bounds_index_is_refused(slot, fn):
    kw = {"dynamics": "f", "running_cost": "c", "terminal_cost": "phi"}
    with pytest.raises(ValueError, match=f"`{slot}` indexes out of bounds"):
        problem(**{kw[slot]: fn})


def test_in_bounds_indices_pass():
    """Negative indices, clipped computed indices and slices within the sizes are not refused."""
    def f(x, u):
        i = jnp.clip(jnp.int64(x[0] * 10), 0, 1)
        return x.at[-1].add(0.1 * u[0] * x[i])

    p = problem(f=f, phi=lambda x: x[-1] ** 2 + x[:2] @ x[:2])
    # 1 + 0.1: exact to an ulp (allclose: 1e-7)
    np.testing.assert_allclose(p.step(np.ones(2), np.ones(1)), [1.0, 1.1])


# -- negative costs, dtypes
def test_a_negative_terminal_cost_is_refused():
    with pytest.raises(ValueError, match=r"`terminal_cost`: phi must be >= 0, Omega_M = \{phi <= M\}"):
        problem(phi=lambda x: jnp.sum(x**2) - 3.0)
    assert problem(phi=lambda x: jnp.sum(x**2) - 2.0).phi(np.ones(2)) == 0.0  # phi(x0) = 0 is allowed


def test_a_negative_running_cost_is_refused():
    with pytest.raises(ValueError, match="`running_cost` must be >= 0"):
        problem(c=lambda x, u: jnp.sum(x**2) - 5.0)


@pytest.mark.parametrize(
    "slot, fn, dtype",
    [
        ("dynamics", lambda x, u: (x + 0.1 * u[0]).astype(jnp.float32), "float32"),
        ("running_cost", lambda x, u: jnp.sum(x**2).astype(jnp.float32), "float32"),
        ("terminal_cost", lambda x: jnp.int64(0) * jnp.int64(x[0]), "int64"),
        ("dynamics", lambda x, u: jnp.round(x).astype(jnp.int64), "int64"),
    ],
)
def test_non_float64_results_are_refused(slot, fn, dtype):
    kw = {"dynamics": "f", "running_cost": "c", "terminal_cost": "phi"}
    with pytest.raises(ValueError, match=f"`{slot}` returns {dtype} at float64 inputs; it must return float64"):
        problem(**{kw[slot]: fn})


def test_x64_off_is_refused():
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match="`jax_enable_x64`"):
            problem()
    finally:
        jax.config.update("jax_enable_x64", True)


# -- the other fields of a Problem
@pytest.mark.parametrize(
    "kw, name, error",
    [
        (dict(M=True), "M", ValueError),
        (dict(M="0.1"), "M", ValueError),
        (dict(beta=True), "beta", ValueError),
        (dict(x0=np.zeros(0)), "x0", ValueError),
        (dict(x0=np.array([1.0 + 1j, 0.0])), "x0", ValueError),
        (dict(name=None), "name", TypeError),
        (dict(starts=(np.zeros((3, 1)),)), r"starts\[0\]", TypeError),
    ],
)
def test_problem_fields_are_refused(kw, name, error):
    with pytest.raises(error, match=f"`{name}`"):
        problem(**kw)


def test_control_dim_true_is_refused():
    with pytest.raises(ValueError, match="`control_dim`"):
        fh.Problem(shift, fh.quadratic_running_cost(np.eye(2), np.eye(1), np.zeros(2)),
                   fh.quadratic_terminal_cost(np.eye(2), np.zeros(2)), np.ones(2), control_dim=True, M=0.1)


# -- Options
@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(second_order="no"), "second_order"),
        (dict(second_order=1), "second_order"),
        (dict(max_iter=True), "max_iter"),
        (dict(max_iter=1e3), "max_iter"),
        (dict(rtol=True), "rtol"),
        (dict(gtol=-1.0), "gtol"),
        (dict(utol=float("nan")), "utol"),
        (dict(alphas=()), "alphas"),
        (dict(alphas=0.5), "alphas"),
        (dict(alphas="0.5"), "alphas"),
        (dict(alphas=(1.0, 1.5)), "alphas"),
        (dict(alphas=(1.0, True)), "alphas"),
        (dict(armijo=1.0), "armijo"),
        (dict(armijo="0.1"), "armijo"),
        (dict(mu_min=0.0), "mu_min"),
        (dict(mu_max=float("inf")), "mu_max"),
        (dict(mu_max=1e-9), "mu_max"),
        (dict(mu_factor=1.0), "mu_factor"),
        (dict(ddp_switch=-1e-3), "ddp_switch"),
        (dict(ddp_alpha=0.0), "ddp_alpha"),
        (dict(ddp_alpha=1.5), "ddp_alpha"),
        (dict(curvature_refresh=float("inf")), "curvature_refresh"),
    ],
)
def test_options_fields_are_refused(kw, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        fh.Options(**kw)


def test_options_max_iter_has_a_limit_with_the_memory_estimate():
    with pytest.raises(ValueError, match=r"`max_iter` must be <= MAX_ITER.*\d GiB"):
        fh.Options(max_iter=10**12)
    assert fh.Options(max_iter=MAX_ITER).max_iter == MAX_ITER


def test_options_values_are_canonical():
    """Validated values are plain Python numbers: equal settings compare and hash equal."""
    a, b = fh.Options(mu_factor=10, second_order=np.bool_(True)), fh.Options(mu_factor=10.0)
    assert a == b and hash(a) == hash(b) and type(a.second_order) is bool


# -- sizes that cannot fit
def test_check_fits_refuses_what_exceeds_the_memory():
    need = _checks.solver_bytes(10**6, 4, 2, second_order=True)
    assert _checks.check_fits(10**6, 4, 2, second_order=True, available=need) == need
    with pytest.raises(ValueError, match=r"`T_max` = 1000000 needs about .* GiB.*smaller `T_max`"):
        _checks.check_fits(10**6, 4, 2, second_order=True, name="T_max", available=need - 1)


def test_a_search_that_cannot_fit_is_refused_before_any_work(monkeypatch):
    """T_max whose arrays exceed the (here: 100 MiB) available memory: refused, nothing compiled."""
    monkeypatch.setattr(_checks, "available_memory", lambda: 100 * 2**20)
    p = car(1)
    T_max = 200_000  # about 0.36 GiB of solver arrays for the car
    before = compile_count()
    with pytest.raises(ValueError, match="`T_max` = 200000 needs about"):
        p.capacities(T_max)
    with pytest.raises(ValueError, match="`T_max` = 200000 needs about"):
        fh.first_hitting_time(p, T_max)
    with pytest.raises(ValueError, match="`capacity` = 200000 needs about"):
        p.solve(5, capacity=T_max)
    assert compile_count() == before


# -- integrators
@pytest.mark.parametrize(
    "make, name, error",
    [
        (lambda: euler(None, 0.1), "ode", TypeError),
        (lambda: euler(shift, 0.0), "dt", ValueError),
        (lambda: euler(shift, -0.1), "dt", ValueError),
        (lambda: euler(shift, 0.1, 2.5), "substeps", ValueError),
        (lambda: euler(shift, 0.1, True), "substeps", ValueError),
        (lambda: rk4(shift, float("nan")), "dt", ValueError),
        (lambda: rk4(shift, True), "dt", ValueError),
    ],
)
def test_integrator_arguments_are_refused(make, name, error):
    with pytest.raises(error, match=f"`{name}`"):
        make()


# -- weights
def test_weights_must_be_real_numbers():
    with pytest.raises(ValueError, match="`Q`.*real"):
        fh.quadratic_running_cost(np.eye(2) * (1 + 1j), np.eye(1), np.zeros(2))
    with pytest.raises(ValueError, match="`S`.*numbers"):
        fh.quadratic_terminal_cost("identity", np.zeros(2))


class _Captured(Exception):
    """Raised by the spy below with the compiled program and the arguments a solve passes it."""


@pytest.mark.slow
def test_solver_bytes_bounds_xla_memory_analysis(monkeypatch):
    """The estimate is an upper bound within 1.5x of XLA's own count for the compiled car
    program (arguments + outputs + temporaries) at a capacity where the per-stage arrays dominate."""
    solve_module = importlib.import_module("freehorizon.ilqr.solve")  # the package's `solve` shadows the module
    program = solve_module.compiled_program

    def spy(*args, **kwargs):
        prog, data, key = program(*args, **kwargs)

        def call(*call_args):
            raise _Captured(prog, call_args)

        return call, data, key

    monkeypatch.setattr(solve_module, "compiled_program", spy)
    p, Tp = car(1), 4000
    for second in (False, True):
        with pytest.raises(_Captured) as captured:
            fh.solve(p, 5, capacity=Tp, options=fh.Options(second_order=second))
        prog, call_args = captured.value.args
        ma = prog.lower(*call_args).compile().memory_analysis()
        xla = ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes - ma.alias_size_in_bytes
        est = _checks.solver_bytes(Tp, 4, 2, second_order=second)
        assert xla <= est <= 1.5 * xla, (second, xla, est)


def test_single_state_paths_check_shapes():
    """step, running, phi, linearize and stage_costs refuse a state or control of another size
    (a u [1] for m = 2 would broadcast inside the car's cost)."""
    p = car(1)
    with pytest.raises(ValueError, match="`u` must have shape \\(2,\\)"):
        p.running(p.x0, np.ones(1))
    with pytest.raises(ValueError, match="`x` must have shape \\(4,\\)"):
        p.step(p.x0[:3], np.zeros(2))
    with pytest.raises(ValueError, match="`u`"):
        p.linearize(p.x0, np.zeros(3))
    with pytest.raises(ValueError, match="`us` must have shape"):
        p.stage_costs(np.tile(p.x0, (3, 1)), np.zeros((2, 1)))
    c, phi = p.stage_costs(np.tile(p.x0, (3, 1)), np.zeros((2, 2)))
    assert c.shape == (2,) and phi.shape == (3,) and c[0] == p.running(p.x0, np.zeros(2))
