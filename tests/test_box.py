"""Control-limited iLQR (control-limited DDP) against independent answers.

    the box QP alone           == enumeration of every active set (random small QPs)
    box-limited LQ at T        KKT conditions of the condensed QP, and == scipy's BVLS on it
    infinite limits            the unbounded solver, bit for bit
    the car, an active limit   every control in the box, J >= the open problem's J at the same T

The condensed QP of an LQ problem, its KKT conditions and the round-off bounds the tolerances
come from: tests/twins.py.
"""

from __future__ import annotations

import itertools

import jax
import numpy as np
import pytest

import freehorizon as fh
from freehorizon import ilqr
from freehorizon.ilqr.boxqp import box_qp
from objective import total_cost
from twins import (
    EPS, bvls, condensed, condensed_value, condensed_value_roundoff, kkt_residual, random_lq, roundoff,
    within_roundoff_of_the_minimizer,
)

CAPACITY = 30  # one program for every LQ horizon here (and one for its limited twin)


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(1.0, np.max(np.abs(b)))


def enumerated_box_qp(H, g, lo, hi):
    """min 0.5 d'Hd + g'd on lo <= d <= hi by trying every active set: each control free, at lo
    or at hi; the free ones solve their block; the feasible point of least cost wins."""
    m = g.shape[0]
    best, best_f = None, np.inf
    for pattern in itertools.product((0, 1, 2), repeat=m):
        pattern = np.array(pattern)
        if np.any(~np.isfinite(lo[pattern == 1])) or np.any(~np.isfinite(hi[pattern == 2])):
            continue
        d = np.where(pattern == 1, lo, np.where(pattern == 2, hi, 0.0))
        F = pattern == 0
        if F.any():
            d[F] = np.linalg.solve(H[np.ix_(F, F)], -(g[F] + H[np.ix_(F, ~F)] @ d[~F]))
        f = 0.5 * d @ H @ d + g @ d
        # feasible up to the rounding of a free control solved onto its bound (|d| < 10 here)
        if np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12) and f < best_f:
            best, best_f = d, f
    return best


def random_box_qp(rng, m):
    """A random SPD H (every third strongly coupled), g, and a box around 0 that cuts it."""
    A = rng.normal(size=(m, m))
    H = A @ A.T + 0.05 * np.eye(m)
    if rng.random() < 1 / 3:
        H = H + 10 * rng.random() * np.ones((m, m))
    g = 3 * rng.normal(size=m)
    lo, hi = -np.abs(rng.normal(size=m)), np.abs(rng.normal(size=m))
    lo[rng.random(m) < 0.2] = -np.inf
    hi[rng.random(m) < 0.2] = np.inf
    return H, g, lo, hi


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_box_qp_equals_the_enumeration_of_active_sets(m):
    rng = np.random.default_rng(m)
    qps = [random_box_qp(rng, m) for _ in range(60)]
    H, g, lo, hi = (np.stack(a) for a in zip(*qps))
    out = jax.vmap(box_qp)(H, g, lo, hi)  # vmap-able: one call for every QP
    active = 0
    for i in range(len(qps)):
        d = np.asarray(out.d[i])
        expected = enumerated_box_qp(H[i], g[i], lo[i], hi[i])
        assert bool(out.converged[i]) and bool(out.ok[i])
        # the final face's Newton step is a Cholesky solve: the KKT conditions to its round-off,
        # and the enumeration's answer within what that round-off allows (roundoff's docstring)
        assert np.all(np.abs(kkt_residual(H[i], g[i], d, lo[i], hi[i])) <= roundoff(H[i], g[i], d))
        assert within_roundoff_of_the_minimizer(d, expected, H[i], g[i], lo[i], hi[i])
        grad = g[i] + H[i] @ d
        clamped = ~np.asarray(out.free[i])
        # clamped = at a bound with the gradient pushing out (the free ones: the residual above)
        assert np.all((d[clamped] == lo[i][clamped]) & (grad[clamped] > 0) | (d[clamped] == hi[i][clamped]) & (grad[clamped] < 0))
        active += clamped.any()
    assert active >= len(qps) // 3  # the boxes cut: many QPs have clamped controls
    # the same answer called one QP at a time with NumPy arrays (the MuJoCo path's inputs)
    one = box_qp(H[0], g[0], lo[0], hi[0])
    np.testing.assert_array_equal(np.asarray(one.d), np.asarray(out.d[0]))


def limited_lq(seed, unstable, T, beta=1.0):
    """A random LQ problem with limits that cut its open optimum: u_min = -0.5 reach, u_max =
    0.4 reach, reach = the largest |u| of each control in the open plan at T."""
    problem, mats = random_lq(seed, unstable=unstable, beta=beta)
    reach = np.max(np.abs(fh.solve(problem, T, capacity=CAPACITY).us), axis=0)
    return problem, problem.replace(u_min=-0.5 * reach, u_max=0.4 * reach), mats


def never_rises(costs, T):
    """The costs of a trace followed by the Solution's total_cost never rise. Between trace entries
    exactly: the program accepts a step only when its J is lower, and repeats J otherwise. The
    last pair up to the rounding of recomputing J = running + beta^T phi on the host: beta^T by at
    most 2 log2(T) + 1 roundings (powers by squaring), then one multiply and one add, on positive
    terms."""
    trace, final = costs[:-1], costs[-1]
    ulps = 2 * np.log2(max(T, 2)) + 3
    return all(b <= a for a, b in zip(trace, trace[1:])) and final <= trace[-1] + ulps * EPS * abs(trace[-1])


def assert_solves_the_condensed_qp(sol, limited, mats, T):
    """The plan is the condensed QP's minimizer up to round-off (KKT conditions, and BVLS's answer
    within what the conditioning of H allows), its cost is the QP's value at the plan, the
    clamped set lies inside the active one with zero feedback rows, and the cost never rises.

    Tolerances. CONVERGED on these LQ problems ends at the stationary test (-d1 <= gtol (1 + |J|):
    the backward pass, exact on a quadratic, finds no step on any stage; the callers assert the
    last iteration accepted none). The plan is then a KKT point of the condensed QP up to the
    round-off of the backward-stable solves that produced it (:func:`roundoff`; the Riccati
    sweep solves the same KKT system stage by stage), and BVLS's answer lies within what that
    round-off and lambda_min(H) allow (:func:`within_roundoff_of_the_minimizer`).
    """
    A, B, Q, R, S, x0 = mats
    H, g, const = condensed(A, B, Q, R, S, x0, T, limited.beta)
    U = sol.us.ravel()
    lo, hi = np.tile(limited.u_min, T), np.tile(limited.u_max, T)
    assert np.all(U >= lo) and np.all(U <= hi)
    at_lo, at_hi = U == lo, U == hi
    assert np.any(at_lo | at_hi)  # some limits are active
    # KKT: free gradients zero, clamped ones pointing out of the box, to round-off
    assert np.all(np.abs(kkt_residual(H, g, U, lo, hi)) <= roundoff(H, g, U))
    # an independent solve: BVLS on the same QP
    ref = bvls(H, g, lo, hi)
    assert within_roundoff_of_the_minimizer(U, ref, H, g, lo, hi)
    # the cost: the QP's value at the plan, to the rounding of the condensed form
    assert abs(sol.total_cost - condensed_value(H, g, const, U)) <= condensed_value_roundoff(H, const, U, T, A.shape[0])
    # the clamped controls the Solution reports sit at a bound, and their feedback rows are zero
    assert np.all((at_lo | at_hi)[sol.clamped.ravel()])
    np.testing.assert_array_equal(sol.K[sol.clamped], 0.0)
    assert never_rises([r.cost for r in sol.trace] + [sol.total_cost], T)  # the line search never raises J


@pytest.mark.parametrize("unstable", [False, True])
@pytest.mark.parametrize("seed, beta", [(0, 1.0), (1, 0.9)])
@pytest.mark.parametrize("T", [1, 7, 30])
def test_limited_lq_solves_the_condensed_qp(seed, beta, unstable, T):
    _, limited, mats = limited_lq(seed, unstable, T, beta)
    sol = fh.solve(limited, T, capacity=CAPACITY)
    assert sol.status is fh.Status.CONVERGED and not sol.trace[-1].accepted, sol.message  # stationary
    assert_solves_the_condensed_qp(sol, limited, mats, T)


def test_infinite_limits_are_the_unbounded_solver_bit_for_bit():
    problem, mats = random_lq(2, unstable=True)
    open_box = problem.replace(u_min=-np.inf, u_max=np.inf)
    assert not open_box.bounded
    a, b = fh.solve(problem, 20, capacity=CAPACITY), fh.solve(open_box, 20, capacity=CAPACITY)
    for name in ("xs", "us", "K", "k"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.total_cost == b.total_cost and a.trace == b.trace
    assert not b.clamped.any() and np.all(b.u_max == np.inf)
    # Far limits run the limited sweep and clamp nothing: the same plan to round-off (another
    # compiled program: XLA may order the same float operations differently): both plans are
    # minimizers of the open condensed QP to round-off (within_roundoff_of_the_minimizer).
    far = fh.solve(problem.replace(u_min=-1e6, u_max=1e6), 20, capacity=CAPACITY)
    assert not far.clamped.any()
    H, g, _ = condensed(*mats, 20, problem.beta)
    assert within_roundoff_of_the_minimizer(far.us.ravel(), a.us.ravel(), H, g, -np.inf, np.inf)
    # K_k = -Quu^-1 Qux from the same recursion in another order: the rounding of 20 Riccati
    # steps, each amplified by cond(Quu) <= 2.2 on this problem: a few hundred ulps at most
    assert rel(far.K, a.K) < 1e-12


def test_problems_differing_only_in_limits_share_one_program():
    problem, _ = random_lq(0, unstable=False)
    fh.solve(problem.replace(u_min=-1.0, u_max=1.0), 7, capacity=CAPACITY)  # compiles (or finds) it
    before = ilqr.compile_count()
    for lim in (0.3, 0.1):
        sol = fh.solve(problem.replace(u_min=-lim, u_max=[lim, np.inf]), 7, capacity=CAPACITY)
        assert np.all(np.abs(sol.us[:, 0]) <= lim) and sol.clamped[:, 0].any()
    assert ilqr.compile_count() == before


def test_a_guess_outside_the_box_is_projected():
    _, limited, mats = limited_lq(3, True, 12)
    guess = np.tile([5.0, -5.0], (12, 1))  # outside on both controls
    sol = fh.solve(limited, 12, guess, capacity=CAPACITY)
    projected = np.clip(guess, limited.u_min, limited.u_max)
    J = total_cost(limited)
    # iLQR started from the projection: the same sum of 13 positive costs along a rollout that
    # amplifies rounding by at most |A|^12 (spectral radius 1.3: ~23), in another order: << 1e-12
    assert sol.trace[0].cost == pytest.approx(float(J(projected)), rel=1e-12)
    assert float(J(guess)) > 2 * sol.trace[0].cost  # and not from the guess, far costlier
    assert np.all(sol.us >= limited.u_min) and np.all(sol.us <= limited.u_max)
    # the same optimum as from zero controls: both minimize the condensed QP to round-off
    H, g, _ = condensed(*mats, 12, limited.beta)
    lo, hi = np.tile(limited.u_min, 12), np.tile(limited.u_max, 12)
    assert within_roundoff_of_the_minimizer(sol.us.ravel(), fh.solve(limited, 12, capacity=CAPACITY).us.ravel(), H, g, lo, hi)


def test_python_driven_backend_solves_the_limited_problem():
    """The loop MuJoCo uses (driven from Python, NumPy bookkeeping, the same backward pass)
    with limits on the backend solves the condensed QP too."""
    T = 12
    _, limited, mats = limited_lq(1, True, T)

    class Driven(ilqr.JaxBackend):
        traceable = False

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.rollout = jax.jit(super().rollout)
            self.derivatives = jax.jit(super().derivatives)
            self.line_search = jax.jit(super().line_search)

    backend = Driven(limited.dynamics, limited.running_cost, limited.terminal_cost, T,
                     second_order=False, u_min=limited.u_min, u_max=limited.u_max)
    guess = np.tile([5.0, -5.0], (T, 1))  # outside the box: projected by the first rollout
    sol = ilqr.solve_backend(backend, limited.x0, T, guess, beta=limited.beta, options=fh.Options(second_order=False))
    assert sol.status is fh.Status.CONVERGED and not sol.trace[-1].accepted, sol.message  # stationary
    assert_solves_the_condensed_qp(sol, limited, mats, T)
    np.testing.assert_array_equal(sol.u_min, limited.u_min)


def test_car_with_an_active_steering_limit():
    from freehorizon.systems.car import car

    steer, T = 0.03, 80
    free = fh.solve(car(1), T)
    assert np.max(np.abs(free.us[:, 1])) > 1.2 * steer  # the open optimum steers past the limit
    sol = fh.solve(car(1, steer_max=steer), T)
    assert sol.status is fh.Status.CONVERGED, sol.message
    assert np.all(np.abs(sol.us[:, 1]) <= steer)
    assert np.max(np.abs(sol.us[:, 1])) == steer  # the limit is used, exactly (the rollout clips)
    assert sol.clamped[:, 1].any() and not sol.clamped[:, 0].any()
    np.testing.assert_array_equal(sol.K[sol.clamped], 0.0)
    # every plan in the box is a plan of the open problem: it cannot be cheaper (both are the
    # optima iLQR reaches from zero controls, on the same branch)
    assert sol.total_cost >= free.total_cost
    assert never_rises([r.cost for r in sol.trace] + [sol.total_cost], T)
