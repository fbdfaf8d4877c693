"""Property tests: iLQR on random linear-quadratic problems equals the finite-horizon Riccati solution.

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
from twins import riccati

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


# ----------------------------------------------------------------------------- box-bounded LQ
# Box limits u_min <= u <= u_max (Problem.u_min / u_max) make FH-OCP a convex QP whose solution
# the Riccati twin no longer gives. Their property goes here: ``lq_cases`` plus drawn limits
# (some active at the unconstrained optimum, some not), the problem built with u_min/u_max, and
# a QP twin in tests/twins.py (the condensed problem min 0.5 U'HU + g'U over the box, by a
# projected Newton or scipy's bounded solver) compared on the cost and on the active set; the
# unconstrained case above is its limit of open boxes.
