"""Property tests: iLQR on random linear-quadratic problems equals the finite-horizon Riccati solution;
with box limits on the controls, the condensed QP's minimizer (the section at the end).

    minimize  J(us) = sum_{k<T} beta^k 0.5 (x_k'Q x_k + u_k'R u_k) + beta^T 0.5 x_T'S x_T
    subject to  x_{k+1} = A x_k + B u_k,  x_0 given

with A stable or unstable (spectral radius rho in [0, 1.6]), Q >= 0, R > 0, S >= 0, T in 1..40 and
beta in (0, 1]. J is a strictly convex quadratic in us (its Hessian is at least
blockdiag(beta^k R)), so iLQR's first Newton step lands on the minimizer and ``twins.riccati``
(the textbook recursion in NumPy, written apart from the solver) gives it independently.

Tolerances, from the solver's stopping rules and float64:
- cost: |J_iLQR - V_0| <= gtol (1 + |V_0|) + 1e-10 |V_0|. A plan is declared stationary once
  the model's decrease -d1 <= gtol (1 + |J|), and on a quadratic the gap J - J* is -d1 / 2, so
  gtol (1 + |J|) bounds what a converged solve may leave (it is the whole cost when V_0 < 1e-14,
  e.g. a stable A with Q = 0 that decays for T steps); 1e-10 relative is 100x the solver's rtol
  and 1e4x the round-off of one T <= 40 rollout (~T eps); measured at most 3.5e-12 over 3,000 draws.
- controls: strong convexity turns the cost bound into one on the controls,
  sum_k beta^k du_k'R du_k <= 2 (J(us) - J*) <= 2 tol_J (no condition number enters).
- gains: K_k of the backward pass is the Riccati gain (for LQ it does not depend on the plan):
  1e-8 relative to max |K|; the recursion is the same few float64 operations per stage, measured
  at most 2e-11 over 3,000 draws.

The class draws Q = L L' + q I with q > 0 whenever rho > 1. A singular Q with an unstable,
unpenalized mode lets the optimal states grow to ~1e5 |x0| (e.g. n = 4, rho = 1.37, T = 34):
J's Hessian in us then has condition ~1e15 and float64 evaluations of the same J disagree by
1e-4 relative between any two methods (the twin's 0.5 x0'P0 x0 and its own rollout included),
while the iLQR controls, evaluated in 60-digit arithmetic, are within 7e-8 of the optimum. No
float64 comparison can test that class, so it is left out; Q = 0 with rho <= 1 stays in.

Compiled programs: every problem is embedded in one program shape (n, m) = (4, 3) at capacity 40
(padded states have zero dynamics, start and weights; padded controls have R = I and B = 0, so
they are exactly 0 at the optimum), so the whole property compiles one program. The nightly
profile adds a native (6, 5) shape: m = 5 takes the general Cholesky (the unrolled one is m <= 4).

Profiles (tests/conftest.py): "fast" (30 examples, the default suite) and "nightly" (1,000
examples per shape, ``make nightly``), both derandomized.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import freehorizon as fh
from freehorizon.systems.linear import linear_dynamics
from twins import (
    EPS, bvls, condensed, condensed_value, condensed_value_roundoff, riccati, roundoff, within_roundoff_of_the_minimizer,
)

CAPACITY = 40  # every horizon 1..40 runs in the one program of this capacity
SHAPE = (4, 3)  # the program's (n, m); smaller problems are embedded in it
RHO_MAX = 1.6


class LQCase(NamedTuple):
    A: np.ndarray  # [n, n]
    B: np.ndarray  # [n, m]
    Q: np.ndarray  # [n, n] >= 0
    R: np.ndarray  # [m, m] > 0
    S: np.ndarray  # [n, n] >= 0, the terminal weight
    x0: np.ndarray  # [n]
    T: int
    beta: float


def _psd(rng, n: int, rank: int, scale: float) -> np.ndarray:
    L = rng.normal(size=(n, rank))
    return scale * L @ L.T / max(rank, 1)


@st.composite
def lq_cases(draw, *, n_max: int = SHAPE[0], m_max: int = SHAPE[1]) -> LQCase:
    """A random LQ problem: sizes, horizon, discount, spectral radius and ranks drawn by hypothesis,
    the matrices from a NumPy generator seeded by it (reproducible from the printed example)."""
    n = draw(st.integers(1, n_max))
    m = draw(st.integers(1, m_max))
    T = draw(st.integers(1, CAPACITY))
    beta = draw(st.one_of(st.just(1.0), st.floats(0.05, 1.0)))
    rho = draw(st.one_of(st.just(0.0), st.floats(1e-3, RHO_MAX)))  # no subnormal A: XLA flushes it to 0
    rank_Q, rank_S = draw(st.integers(0, n)), draw(st.integers(0, n))
    q = draw(st.floats(1e-2, 1.0)) if rho > 1 else draw(st.one_of(st.just(0.0), st.floats(1e-2, 1.0)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = rng.normal(size=(n, n))
    radius = max(abs(np.linalg.eigvals(A)))
    A = A / radius * rho if radius > 0 else A
    B = rng.normal(size=(n, m))
    Q = _psd(rng, n, rank_Q, 10 ** rng.uniform(-2, 2)) + q * np.eye(n)
    S = _psd(rng, n, rank_S, 10 ** rng.uniform(-2, 3))
    R = _psd(rng, m, m, 1.0) + 10 ** rng.uniform(-3, 1) * np.eye(m)
    x0 = rng.normal(size=n) * 10 ** rng.uniform(-1, 1)
    return LQCase(A, B, Q, R, S, x0, T, beta)


def _embedded_problem(case: LQCase, shape: tuple[int, int]) -> fh.Problem:
    """The case as a Problem of ``shape`` (N, M'): states n..N have A = 0, x0 = 0, Q = S = 0;
    controls m..M' have B = 0, R = I (decoupled, so their optimum is u = 0)."""
    N, Mu = shape
    n, m = case.B.shape
    A, B, Q, S = np.zeros((N, N)), np.zeros((N, Mu)), np.zeros((N, N)), np.zeros((N, N))
    R, x0 = np.eye(Mu), np.zeros(N)
    A[:n, :n], B[:n, :m], Q[:n, :n], S[:n, :n], R[:m, :m], x0[:n] = case.A, case.B, case.Q, case.S, case.R, case.x0
    Q, S, R = (0.5 * (W + W.T) for W in (Q, S, R))
    return fh.Problem(linear_dynamics(A, B), fh.quadratic_running_cost(Q, R, np.zeros(N)),
                      fh.quadratic_terminal_cost(S, np.zeros(N)), x0, control_dim=Mu, M=1.0, beta=case.beta)


def check_ilqr_equals_riccati(case: LQCase, shape: tuple[int, int] = SHAPE) -> None:
    n, m = case.B.shape
    sol = fh.solve(_embedded_problem(case, shape), case.T, capacity=CAPACITY)
    twin = riccati(case.A, case.B, 0.5 * (case.Q + case.Q.T), 0.5 * (case.R + case.R.T), 0.5 * (case.S + case.S.T),
                   case.x0, case.T, case.beta)
    assert sol.converged, sol.message
    gtol = fh.Options().gtol
    tol_J = gtol * (1 + abs(twin.V0)) + 1e-10 * abs(twin.V0)
    assert abs(sol.total_cost - twin.V0) <= tol_J, (sol.total_cost, twin.V0)
    du = sol.us[:, :m] - twin.us
    weighted = np.sum(case.beta ** np.arange(case.T) * np.einsum("ki,ij,kj->k", du, case.R, du))
    assert weighted <= 2 * tol_J, weighted
    np.testing.assert_allclose(sol.K[:, :m, :n], twin.K, rtol=0, atol=1e-8 * np.max(np.abs(twin.K)))
    # the embedding's padding stays exactly where the optimum puts it
    assert not np.any(sol.us[:, m:]) and not np.any(sol.xs[:, n:])
    assert not np.any(sol.K[:, m:, :]) and not np.any(sol.K[:, :, n:])


@given(lq_cases())
def test_ilqr_equals_riccati(case):
    check_ilqr_equals_riccati(case)


@pytest.mark.slow
@settings(settings.get_profile("nightly"))
@given(lq_cases())
def test_ilqr_equals_riccati_nightly(case):
    check_ilqr_equals_riccati(case)


@pytest.mark.slow
@settings(settings.get_profile("nightly"))
@given(lq_cases(n_max=6, m_max=5))
def test_ilqr_equals_riccati_nightly_general_cholesky(case):
    check_ilqr_equals_riccati(case, shape=(6, 5))


# ----------------------------------------------------------------------------- box-limited LQ
# Limits u_min <= u <= u_max make FH-OCP a convex QP that the Riccati twin no longer solves: the
# condensed QP (tests/twins.py) is solved by scipy's BVLS and the plan checked against the KKT
# conditions. The class: lq_cases with rho <= BOX_RHO_MAX and T <= BOX_T_MAX, where the
# condensed form's entries (~rho^2T) stay far from float64's range, and each control's limits
# drawn as fractions of its reach in the open optimum (some cut it, some do not, some open).

BOX_RHO_MAX, BOX_T_MAX = 1.2, 20
BOX_CAPACITY = BOX_T_MAX


@st.composite
def box_lq_cases(draw):
    """(case, u_min [m], u_max [m]): an LQ case of the box class and limits around 0 whose
    fractions of the open optimum's reach are drawn (< 1 cuts it, inf leaves a side open)."""
    case = draw(lq_cases())
    rho = max(abs(np.linalg.eigvals(case.A)))
    if rho > BOX_RHO_MAX:  # rescale into the class (the draw stays seeded and shrinkable)
        case = case._replace(A=case.A / rho * BOX_RHO_MAX)
    case = case._replace(T=min(case.T, BOX_T_MAX))
    m = case.B.shape[1]
    open_plan = riccati(case.A, case.B, 0.5 * (case.Q + case.Q.T), 0.5 * (case.R + case.R.T),
                        0.5 * (case.S + case.S.T), case.x0, case.T, case.beta).us
    reach = np.max(np.abs(open_plan), axis=0)
    reach = np.where(reach > 0, reach, 1.0)  # an open optimum at u = 0 (Q = S = 0): limits of 1
    side = st.one_of(st.floats(0.1, 1.5), st.just(np.inf))
    lo = np.array([draw(side) for _ in range(m)]) * reach
    hi = np.array([draw(side) for _ in range(m)]) * reach
    return case, -lo, hi


def check_box_lq(case: LQCase, u_min, u_max) -> None:
    n, m = case.B.shape
    T = case.T
    pad = SHAPE[1] - m  # padded controls: B = 0, R = I, optimum 0 inside a box [-1, 1]
    problem = _embedded_problem(case, SHAPE).replace(u_min=np.r_[u_min, -np.ones(pad)], u_max=np.r_[u_max, np.ones(pad)])
    sol = fh.solve(problem, T, capacity=BOX_CAPACITY)
    assert sol.status is fh.Status.CONVERGED and not sol.trace[-1].accepted, sol.message  # the stationary stop
    H, g, const = condensed(case.A, case.B, 0.5 * (case.Q + case.Q.T), 0.5 * (case.R + case.R.T),
                            0.5 * (case.S + case.S.T), case.x0, T, case.beta)
    U = sol.us[:, :m].ravel()
    lo, hi = np.tile(u_min, T), np.tile(u_max, T)
    ref = bvls(H, g, lo, hi)  # the QP solver's minimizer
    # Tolerances. The stationary stop leaves a model decrease -d1 <= eps = gtol (1 + |J|), and on
    # an LQ problem the model is exact: the plan's gap J(U) - J* is at most eps (checked below
    # against BVLS). Strong convexity turns the gap into |U - U*|^2 <= 2 eps / lambda_min(H),
    # which moves the gradient by at most |H|_2 sqrt(2 eps / lambda_min); round-off adds what a
    # backward-stable solve leaves (twins.roundoff).
    eps = fh.Options().gtol * (1 + abs(sol.total_cost))
    lam = np.linalg.eigvalsh(H)
    tol = roundoff(H, g, U) + lam[-1] * np.sqrt(2 * eps / lam[0])
    # KKT: the plan is in the box; the multipliers of the active bounds (nu_lo = grad at a lower
    # bound, nu_hi = -grad at an upper one, 0 elsewhere: complementarity) are >= 0; the
    # Lagrangian's gradient grad - nu_lo + nu_hi is 0 on every control (stationarity)
    assert np.all(lo <= U) and np.all(U <= hi)
    grad = H @ U + g
    at_lo, at_hi = U == lo, U == hi
    nu_lo, nu_hi = np.where(at_lo, grad, 0.0), np.where(at_hi, -grad, 0.0)
    assert np.all(nu_lo >= -tol) and np.all(nu_hi >= -tol)
    assert np.all(np.abs(grad - nu_lo + nu_hi) <= tol)
    # the QP solver's minimizer: within what the residuals and lambda_min(H) allow of the plan,
    # and no cheaper by more than eps (the difference written without const: no cancellation;
    # its rounding bounded as twins.roundoff's)
    assert within_roundoff_of_the_minimizer(U, ref, H, g, lo, hi)
    d = U - ref
    gap = 0.5 * d @ H @ d + (H @ ref + g) @ d
    assert gap <= eps + roundoff(H, g, ref) @ np.abs(d) + U.size * EPS * np.abs(d) @ np.abs(H) @ np.abs(d)
    # the cost is the QP's value at the plan, to the rounding of the condensed form
    assert abs(sol.total_cost - condensed_value(H, g, const, U)) <= condensed_value_roundoff(H, const, U, T, n)
    # the padding stays at its optimum 0, inside its box
    assert not np.any(sol.us[:, m:]) and not np.any(sol.xs[:, n:])


@given(box_lq_cases())
def test_box_lq_plan_is_the_qp_minimizer(drawn):
    check_box_lq(*drawn)


@pytest.mark.slow
@settings(settings.get_profile("nightly"))
@given(box_lq_cases())
def test_box_lq_plan_is_the_qp_minimizer_nightly(drawn):
    check_box_lq(*drawn)
