"""MuJoCo systems: linearization vs a slow twin, agreement with a JAX twin, determinism, rejection.

Tolerances:
- mjd_transitionFD (centered, eps = 1e-6) against the twin's centered differences through mj_step
  (same eps): both carry O(eps^2 f''') truncation (~1e-12 here) and O(1e-16 |x| / eps) ~ 1e-10
  round-off, so 1e-6 relative to max|A| is a wide margin that still catches any convention error
  (a wrong quaternion tangent gives O(1) differences).
- MuJoCo pendulum vs the JAX pendulum: f is the same map to round-off (both semi-implicit Euler),
  and centered FD gradients are exact to ~1e-10, so the two stationary points differ by that
  divided by the curvature (R = 2): 1e-6 on u and 1e-9 relative on J, once both solvers stop on
  the step size (measured: 4e-8 on u, 6e-14 on J).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import freehorizon as fh
from freehorizon import ilqr, systems
from freehorizon.horizon import Rule, extend_controls
from freehorizon.problem import System
from freehorizon.systems.fish import fish
from freehorizon.systems.mujoco import (InitialGuess, MujocoSystem, PointTerm, QuadraticCost, Squash, StateTerm,
                                        difference, difference_into, load_model)
from twins import central_jacobian

EPS = 1e-6


def _fish_state(s, rng):
    """A generic fish state: case 2's yawed quaternion, tilted by a random rotation, moving."""
    x = s.x0.copy()
    x = s.integrate(x, np.concatenate([0.3 * rng.standard_normal(s.model.nv), 0.2 * rng.standard_normal(s.model.nv)]))
    return x


@pytest.mark.parametrize("substeps", [1, 3])
def test_fish_linearization_equals_twin(substeps):
    s = fish(2, centered=True, substeps=substeps, threads=1)
    rng = np.random.default_rng(0)
    x, u = _fish_state(s, rng), 0.5 * rng.standard_normal(s.control_dim)
    # (a normalized quaternion: |q| = 1 to a few ulps)
    assert abs(np.linalg.norm(x[3:7]) - 1) < 1e-12 and abs(x[3]) < 0.99  # a real rotation
    A, B = s.linearize(x, u)
    # the twin: centered differences of f through mj_step, in the tangent space
    A_t, B_t = central_jacobian(s.step, x, u, difference=s.difference, integrate=s.integrate, h=EPS)
    # both are central differences of the same f at the same step EPS, evaluated in different
    # orders: they share the truncation error and differ by round-off ~ eps |f| / EPS
    assert np.abs(A - A_t).max() <= 1e-6 * np.abs(A).max()
    assert np.abs(B - B_t).max() <= 1e-6 * np.abs(B).max()
    # and the backend's per-stage derivatives are the same numbers
    b = s.backend(2)
    D = b.derivatives(np.stack([x, x, x]), np.stack([u, u]), 1)
    np.testing.assert_array_equal(D.fx[0], A)
    np.testing.assert_array_equal(D.fu[0], B)
    np.testing.assert_array_equal(D.fx[1], np.eye(s.tangent_dim))  # stage k >= T is a no-op


def test_fish_cost_gradient_is_finite_difference():
    s = fish(2, threads=1)
    rng = np.random.default_rng(1)
    x, u = _fish_state(s, rng), rng.standard_normal(s.control_dim)
    D = s.backend(1).derivatives(np.stack([x, x]), u[None], 1)
    n = s.tangent_dim
    g = np.array([(s.running(s.integrate(x, e), u) - s.running(s.integrate(x, -e), u)) / (2 * EPS) for e in EPS * np.eye(n)])
    gp = np.array([(s.phi(s.integrate(x, e)) - s.phi(s.integrate(x, -e))) / (2 * EPS) for e in EPS * np.eye(n)])
    # centered FD of a quadratic in p(x) (p = torso position, linear in the tangent): ~1e-9 accurate
    np.testing.assert_allclose(D.cx[0], g, atol=1e-6 * (1 + np.abs(g).max()))
    np.testing.assert_allclose(D.px, gp, atol=1e-6 * (1 + np.abs(gp).max()))
    # (cu = 0.1 u in closed form: one multiply each)
    np.testing.assert_allclose(D.cu[0], 0.1 * u, rtol=1e-12)


# ----------------------------------------------------------------------------- MuJoCo vs JAX pendulum

MASS, LENGTH, DT, G = 0.5, 0.5, 0.1, 9.81
PENDULUM_XML = f"""
<mujoco>
  <option timestep="{DT}" integrator="Euler" gravity="0 0 -{G}"/>
  <worldbody>
    <body name="pole">
      <joint name="hinge" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 -{LENGTH}" mass="{MASS}" diaginertia="1e-9 1e-9 1e-9"/>  <!-- geoms add no mass -->
      <site name="tip" pos="0 0 -{LENGTH}"/>
      <geom type="capsule" fromto="0 0 0 0 0 -{LENGTH}" size="0.02" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor joint="hinge" gear="1"/></actuator>
</mujoco>
"""
INERTIA = MASS * LENGTH**2 + 1e-9
X_UP = np.array([np.pi, 0.0])
S_UP = 50.0 * np.eye(2)


def _jax_pendulum(x, u):
    """Semi-implicit Euler, as MuJoCo's Euler integrator: v' = v + h a(q, u), q' = q + h v'."""
    v = x[1] + DT * (u[0] - MASS * G * LENGTH * jnp.sin(x[0])) / INERTIA
    return jnp.stack([x[0] + DT * v, v])


def _pendulums():
    mj = MujocoSystem(
        load_model(PENDULUM_XML),
        np.zeros(2),
        QuadraticCost((StateTerm(X_UP, np.eye(2)),), R=2.0 * np.eye(1)),
        QuadraticCost((StateTerm(X_UP, S_UP),)),
        M=0.1,
        centered=True,
        threads=2,
    )
    jx = fh.Problem(
        _jax_pendulum,
        fh.quadratic_running_cost(np.eye(2), 2.0 * np.eye(1), X_UP),
        fh.quadratic_terminal_cost(S_UP, X_UP),
        np.zeros(2),
        control_dim=1,
        M=0.1,
    )
    return mj, jx


def test_pendulum_dynamics_agree():
    mj, jx = _pendulums()
    rng = np.random.default_rng(2)
    for _ in range(5):
        x, u = rng.standard_normal(2), rng.standard_normal(1)
        # the same semi-implicit Euler step in C and in JAX: a few ulps of |x| ~ 1
        np.testing.assert_allclose(mj.step(x, u), np.asarray(jx.dynamics(jnp.asarray(x), jnp.asarray(u))), rtol=1e-12, atol=1e-12)


def test_pendulum_same_ilqr_solution_as_jax():
    mj, jx = _pendulums()
    T = 30
    # Stop on the step size, not on the cost change: a relative cost change of rtol leaves u
    # off by ~sqrt(rtol J / curvature) (1e-6 at the default rtol = 1e-12), more than the FD error.
    opts = fh.Options(max_iter=300, rtol=0.0, utol=1e-14, gtol=1e-20)
    a = mj.solve(T, options=opts)
    b = fh.solve(jx, T, options=opts)
    assert a.status is fh.Status.CONVERGED and b.status is fh.Status.CONVERGED
    # the two models' optima differ by their dynamics' difference (round-off, above) through the
    # FD linearization the iterations use (error ~ 1e-7 at its step); the cost to second order in
    # that plan difference (stationary), its terminal part to first order
    np.testing.assert_allclose(a.us, b.us, atol=1e-6)
    np.testing.assert_allclose(a.xs, b.xs, atol=1e-6)
    assert abs(a.total_cost - b.total_cost) <= 1e-9 * b.total_cost
    assert abs(a.terminal_cost - b.terminal_cost) <= 1e-6 * (1 + b.terminal_cost)


# ----------------------------------------------------------------------------- determinism, threads, rejection


def test_fish_solve_is_deterministic_and_thread_independent():
    T = 15
    opts = fh.Options(max_iter=4)
    one = fish(1, threads=1).solve(T, options=opts, capacity=16)
    two = fish(1, threads=2).solve(T, options=opts, capacity=16)
    runs = []
    for parallel in ("process", "thread"):  # forked worker processes (the default) and threads
        fast = fish(1, threads=2).replace(parallel=parallel)
        fast.backend(16).parallel_min_T = 1  # force the parallel paths at this small T
        runs.append(fast.solve(T, options=opts, capacity=16))
        fast.backend(16).close()
    assert np.all(np.isfinite(one.xs)) and np.isfinite(one.total_cost)
    for s in (two, *runs):
        np.testing.assert_array_equal(one.us, s.us)
        np.testing.assert_array_equal(one.xs, s.xs)
        assert one.total_cost == s.total_cost
    assert one.total_cost < one.trace[0].cost  # iLQR lowered the cost of the gait seed
    # (MuJoCo normalizes the quaternion every step: |q| = 1 to a few ulps)
    np.testing.assert_allclose(np.linalg.norm(one.xs[:, 3:7], axis=1), 1.0, atol=1e-12)  # unit quaternions


def test_ilqr_model_slope_is_the_true_slope_along_the_step():
    """d/dalpha J(rollout of u = us + alpha k + K (x (-) xs)) at alpha = 0 equals the backward
    pass's d1 = sum k'Qu (mu = 0): the whole chain (squash, substeps, tangent space, closed-loop
    rollout, costs) is first-order consistent. Measured: 8e-8 relative (the O(h^2 J''') error of
    the centered difference of J, h = 1e-5; J is strongly curved along the step), 4e-6 with forward
    FD derivatives; 1e-6 separates the two, and a wrong sign or frame anywhere gives O(1)."""
    T = 20
    s = fish(1, substeps=5, centered=True, threads=1)
    b = s.backend(T)
    r = b.rollout(s.x0, s.guess(T), T, 1.0)
    D = b.derivatives(r.xs, r.us, T)
    bw = ilqr.backward_pass(D, 0.0, 1.0, T)
    assert bool(bw.ok) and float(bw.d1) < 0
    h = 1e-5
    J = [(lambda ls: float(ls.running[0] + ls.phi[0]))(b.line_search(s.x0, r.xs, r.us, bw.K, bw.k, np.array([a]), T, 1.0))
         for a in (h, -h)]
    slope = (J[0] - J[1]) / (2 * h)
    # central difference at h = 1e-5 of the line search's J(alpha): truncation h^2 |J'''| and
    # round-off eps |J| / h ~ 1e-11 |J|; d1 the model's slope from FD derivatives (~1e-7)
    assert slope == pytest.approx(float(bw.d1), rel=1e-6)


def test_warm_start_padding_continues_the_seed():
    """Trailing exact-zero rows (extend_controls' padding) become the seed's rows for those stages;
    zero rows inside the guess and guesses without padding are left alone."""
    s = fish(1, threads=1, seed_padding=True)
    guess = s.initial_guess
    assert guess.pad == "seed" and guess.replace_zeros
    rng = np.random.default_rng(3)
    us = rng.standard_normal((6, 5))
    us[2] = 0.0  # a zero row inside: not padding
    padded = extend_controls(us, 10)
    out = guess.resolve(padded, 10, 5)
    np.testing.assert_array_equal(out[:6], us)
    np.testing.assert_array_equal(out[6:], s.guess(10)[6:])
    np.testing.assert_array_equal(guess.resolve(us, 6, 5), us)
    a = s.solve(10, padded, options=fh.Options(max_iter=1))
    b = s.solve(10, out, options=fh.Options(max_iter=1))
    np.testing.assert_array_equal(a.us, b.us)  # solve applies the padding rule itself
    zeros = s.replace(initial_guess=dataclasses.replace(guess, pad="zeros"))
    off = zeros.solve(10, padded, options=fh.Options(max_iter=1))
    assert off.trace[0].cost != a.trace[0].cost  # without the rule the zero tail is used as given


def test_initial_guess_rules_are_explicit():
    """The fish replaces an all-zero guess by its gait (u = 0 is a stationary point); a system
    without a seed uses the guess as given; extends=prev is us_init = prev.us padded with zeros."""
    s = fish(1, threads=1)
    opts = fh.Options(max_iter=1)
    np.testing.assert_array_equal(s.initial_guess.resolve(np.zeros((8, 5)), 8, 5), s.guess(8))
    np.testing.assert_array_equal(s.solve(8, np.zeros((8, 5)), options=opts).us, s.solve(8, options=opts).us)
    keep = s.replace(initial_guess=dataclasses.replace(s.initial_guess, replace_zeros=False))
    np.testing.assert_array_equal(keep.initial_guess.resolve(np.zeros((8, 5)), 8, 5), np.zeros((8, 5)))
    np.testing.assert_array_equal(InitialGuess().controls(4, 2), np.zeros((4, 2)))
    prev = s.solve(6, options=opts)
    a = s.solve(10, extends=prev, options=opts)
    b = s.solve(10, extend_controls(prev.us, 10), options=opts)
    np.testing.assert_array_equal(a.us, b.us)
    np.testing.assert_array_equal(a.xs, b.xs)
    with pytest.raises(ValueError, match="`us_init` or `extends`"):
        s.solve(10, b.us, extends=prev)
    with pytest.raises(ValueError, match="`pad`"):
        InitialGuess(s.guess, pad="wave")
    with pytest.raises(ValueError, match="need a `seed`"):
        InitialGuess(replace_zeros=True)
    with pytest.raises(TypeError, match="`initial_guess`"):
        s.replace(initial_guess=s.guess)


def test_system_protocol_and_capacities():
    s = fish(1, threads=1)
    assert isinstance(s, System)
    assert s.capacities(10) == [10] and s.capacities(70) == [16, 64, 70] and s.capacities(300) == [16, 64, 256, 300]
    with pytest.raises(ValueError, match="`T_max`"):
        s.capacities(0)
    b = s.backend(4)
    xs, us = np.stack([s.x0] * 5), s.guess(4)
    D = b.derivatives(xs, us, 4)
    # a continuation copies stages k < start from `previous` and computes only the others: a
    # `previous` of sevens shows where each stage came from
    stage_fields = ("fx", "fu", "cx", "cu", "cxx", "cuu", "cux")
    sevens = D._replace(**{name: np.full_like(np.asarray(getattr(D, name)), 7.0) for name in stage_fields})
    computed = b.stats["derivative_stages"]
    again = b.derivatives(xs, us, 4, start=2, previous=sevens)
    assert b.stats["derivative_stages"] - computed == 2
    for name in stage_fields:
        np.testing.assert_array_equal(getattr(again, name)[:2], 7.0)
        np.testing.assert_array_equal(getattr(again, name)[2:4], getattr(D, name)[2:4])  # f is pure: the same numbers
    for name in ("px", "pxx"):  # the terminal model is always computed
        np.testing.assert_array_equal(getattr(again, name), getattr(D, name))


def test_tangent_and_squash_have_one_definition():
    """The hot loop's allocation-free forms write exactly what the slow paths return."""
    s = fish(2, threads=1)
    rng = np.random.default_rng(4)
    x_ref, x = _fish_state(s, rng), _fish_state(s, rng)
    dx = np.full(s.tangent_dim, np.nan)
    assert difference_into(dx, s.model, x_ref, x) is dx
    np.testing.assert_array_equal(dx, difference(s.model, x_ref, x))
    # (integrate then difference: exact inverse maps up to the quaternion product's round-off)
    np.testing.assert_allclose(s.difference(x_ref, s.integrate(x_ref, dx)), dx, atol=1e-12)
    squash = s.sigma
    assert isinstance(squash, Squash) and squash.active
    u = 3.0 * rng.standard_normal((7, s.control_dim))
    ctrl = np.empty_like(u)
    assert squash.apply_into(ctrl, u) is ctrl
    lo, hi = s.model.actuator_ctrlrange[:, 0], s.model.actuator_ctrlrange[:, 1]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    np.testing.assert_array_equal(ctrl, mid + half * np.tanh((u - mid) / half))  # all 5 are ctrl-limited
    np.testing.assert_array_equal(squash.apply(u), ctrl)
    np.testing.assert_array_equal(squash.slope(u), 1.0 - np.tanh((u - mid) / half) ** 2)
    off = Squash.of(s.model, enabled=False)
    assert not off.active
    np.testing.assert_array_equal(off.apply(u), u)
    np.testing.assert_array_equal(off.slope(u), np.ones_like(u))


def test_solution_costs_match_the_plan():
    s = fish(1, threads=1)
    sol = s.solve(10, options=fh.Options(max_iter=2), capacity=16)
    assert sol.xs.shape == (11, 27) and sol.us.shape == (10, 5) and sol.K.shape == (10, 5, 26)
    x = s.x0
    running = 0.0
    for k in range(10):
        running += s.running(x, sol.us[k])
        x = s.step(x, sol.us[k])
    np.testing.assert_allclose(x, sol.xs[-1], rtol=0, atol=0)
    # the same states (bit for bit, above): only the order of summing 10 positive costs differs
    assert running == pytest.approx(sol.running_cost, rel=1e-12)
    assert s.phi(x) == pytest.approx(sol.terminal_cost, rel=1e-12)


def test_blown_up_rollout_costs_infinity():
    s = fish(1, threads=1)
    b = s.backend(5)
    x0 = s.x0.copy()
    x0[s.model.nq :] = 1e12  # MuJoCo's bad-qvel warning (it would silently reset the data)
    r = b.rollout(x0, np.zeros((5, 5)), 5, 1.0)
    assert r.running == np.inf and r.phi == np.inf


def test_validation_names_the_argument():
    mj, _ = _pendulums()
    with pytest.raises(ValueError, match="`substeps`"):
        mj.replace(substeps=0)
    with pytest.raises(ValueError, match="`us_init`"):
        mj.solve(5, np.zeros((4, 1)))
    with pytest.raises(ValueError, match="`threads`"):
        mj.replace(threads=0)
    with pytest.raises(ValueError, match="`line_search_batch`"):
        mj.replace(line_search_batch=0)
    with pytest.raises(ValueError, match="`parallel`"):
        mj.replace(parallel="gpu")
    with pytest.raises(ValueError, match="`beta`"):
        mj.replace(beta=1.5)
    with pytest.raises(ValueError, match="`capacity`"):
        mj.backend(0)
    with pytest.raises(ValueError, match="no site named"):
        mj.replace(running_cost=QuadraticCost((PointTerm("site", "nose", np.zeros(3), np.eye(3)),)))


@pytest.mark.parametrize("name", ["fish-case1", "fish-case2", "swimmer3", "swimmer6"])
def test_registered_mujoco_systems(name):
    s = systems.make(name, threads=1)
    assert isinstance(s, MujocoSystem) and s.M > 0 and 0 < s.beta <= 1
    T = 3
    us = s.guess(T)
    x = s.x0
    for k in range(T):
        x = s.step(x, us[k])
    assert np.all(np.isfinite(x)) and np.isfinite(s.phi(x))
    A, B = s.linearize(x, us[0])
    assert A.shape == (s.tangent_dim, s.tangent_dim) and B.shape == (s.tangent_dim, s.control_dim)
    a = s.solve(T, options=fh.Options(max_iter=2), capacity=16)
    b = s.solve(T, options=fh.Options(max_iter=2), capacity=16)
    np.testing.assert_array_equal(a.us, b.us)
    assert isinstance(a, ilqr.Solution)


def test_killed_sweep_resumes_to_the_identical_result(tmp_path):
    """A sweep interrupted after a checkpoint and rerun gives the same T*, table and plan."""
    mj, _ = _pendulums()
    opts = fh.Options(max_iter=60)
    args = dict(rule=Rule(T_min=14, restart_every=0), options=opts)  # T* = 20 (measured)
    full = fh.first_hitting_time(mj, 24, checkpoint_dir=tmp_path / "full", **args)
    assert full.T_star is not None and 14 < full.T_star <= 24

    class Killed(Exception):
        pass

    def kill_at(event):
        if event.data.T == full.T_star - 3:
            raise Killed

    with pytest.raises(Killed):
        fh.first_hitting_time(mj, 24, checkpoint_dir=tmp_path / "run", progress=kill_at, **args)
    resumed = fh.first_hitting_time(mj, 24, checkpoint_dir=tmp_path / "run", **args)
    assert resumed.T_star == full.T_star and resumed.J_M == full.J_M
    assert resumed.table == full.table
    np.testing.assert_array_equal(resumed.solution.us, full.solution.us)


def test_sweep_extends_to_a_larger_T_max(tmp_path):
    """A MuJoCo sweep stopped short of T* (T_max = 17) and rerun with T_max = 24 equals the sweep
    to 24 at once: the capacity buckets differ (17 vs 24) and the plans do not."""
    mj, _ = _pendulums()
    args = dict(rule=Rule(T_min=14, restart_every=0), options=fh.Options(max_iter=60))
    full = fh.first_hitting_time(mj, 24, **args)
    short = fh.first_hitting_time(mj, 17, checkpoint_dir=tmp_path, **args)
    assert short.T_star is None and full.T_star > 17
    extended = fh.first_hitting_time(mj, 24, checkpoint_dir=tmp_path, **args)
    assert extended.table == full.table and extended.J_M == full.J_M
    np.testing.assert_array_equal(extended.solution.us, full.solution.us)


def test_video_writes_a_gif_or_says_why(tmp_path):
    from freehorizon.report.video import NoGLError, gl_available, render_plan

    mj, _ = _pendulums()
    xs = np.array([[0.0, 0.0], [0.5, 1.0], [1.0, 0.0]])
    ok, why = gl_available()
    if ok:
        path = render_plan(mj, xs, tmp_path / "p.gif", width=64, height=48)
        from PIL import Image

        assert Image.open(path).n_frames == 3
    else:
        assert "MUJOCO_GL" in why
        with pytest.raises(NoGLError, match="MUJOCO_GL"):
            render_plan(mj, xs, tmp_path / "p.gif")
