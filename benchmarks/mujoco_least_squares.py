"""An independent optimality check of a fish plan: the same fixed-horizon problem by another optimizer.

The fish's FH-OCP at horizon T (freehorizon.systems.fish, box limits: u = ctrl in [-1, 1]) is a
nonlinear least-squares problem in the controls u [T, m] (single shooting):

    J_T(u) = 0.5 |r(u)|^2,   r = [ sqrt(q) (p_k - p*) ]_{k < T}, [ sqrt(rho) u_k ]_{k < T}, sqrt(S) (p_T - p*)

with p_k the torso position after k control steps from x0 (q = 9, rho = 0.1, S = 24000: the
fish's own weights). ``mujoco.minimize.least_squares`` (MuJoCo's box-bounded Levenberg-Marquardt
with a finite-difference Jacobian of the residual; the rollouts by ``mujoco.rollout``, native
threads) solves it from two starts:

    seed   the fish's gait seed, the start of freehorizon's cold solve at T
    plan   freehorizon's plan (``--result``: the plan at T* of a sweep's result.json; otherwise
           freehorizon's cold solve at T under the sweep's Options)

and every plan's J_T is re-evaluated by freehorizon's own rollout (``MujocoBackend.rollout``), so
all rows are costs of the same function. The check passes when freehorizon's J_T is within 1 % of
the better least-squares J_T, or lower:  J_fh <= 1.01 min(J_ls(seed), J_ls(plan)).

    python benchmarks/mujoco_least_squares.py [--case 1] [--T 130] [--result DIR/result.json]
        [--max-iter 100] [--threads 2] [--json] [--no-append]
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._common import markdown_table, parser, report, run_with_json  # noqa: E402

import mujoco  # noqa: E402
from mujoco import minimize, rollout  # noqa: E402

from freehorizon.experiments.mujoco import SweepConfig  # noqa: E402
from freehorizon.systems import fish as fish_module  # noqa: E402

TOLERANCE = 0.01  # freehorizon's J_T may exceed the better least-squares J_T by this fraction


class ShootingResidual:
    """r(u) of the module docstring for a batch of control sequences (columns of ``U`` [T m, k])."""

    def __init__(self, system, T: int, threads: int):
        self.system, self.T = system, T
        self.model = system.model
        self.datas = [mujoco.MjData(self.model) for _ in range(threads)]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        d = self.datas[0]
        m = self.model
        d.qpos[:] = system.x0[: m.nq]
        d.qvel[:] = system.x0[m.nq : m.nq + m.nv]
        mujoco.mj_forward(m, d)
        self.state0 = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, self.state0, spec)
        self.p0 = d.body("torso").xpos.copy()
        self.q = np.sqrt(fish_module.Q_TORSO)
        self.rho = np.sqrt(fish_module.R_CONTROL)
        self.s = np.sqrt(2 * system.M / fish_module.RADIUS**2)
        self.target = fish_module.TARGET
        self.evaluations = 0

    def positions(self, us: np.ndarray) -> np.ndarray:
        """Torso positions p_1 .. p_T [k, T, 3] of control sequences us [k, T, m]."""
        k = us.shape[0]
        control = np.repeat(us, self.system.substeps, axis=1)  # each control held for `substeps` physics steps
        state, _ = rollout.rollout(self.model, self.datas, self.state0, control)
        after = state[:, self.system.substeps - 1 :: self.system.substeps]  # [k, T, nstate]
        self.evaluations += k
        return after[:, :, 1:4]  # state = (time, qpos, ...): the free joint's position is the torso's

    def __call__(self, U: np.ndarray) -> np.ndarray:
        T, m = self.T, self.system.control_dim
        us = U.T.reshape(-1, T, m)
        p = self.positions(us)
        k = us.shape[0]
        track = np.concatenate([np.broadcast_to(self.p0, (k, 1, 3)), p[:, :-1]], axis=1) - self.target
        r = np.concatenate([
            (self.q * track).reshape(k, -1),
            (self.rho * us).reshape(k, -1),
            self.s * (p[:, -1] - self.target),
        ], axis=1)
        return r.T


@dataclasses.dataclass(frozen=True)
class Row:
    plan: str
    J_T: float  # by freehorizon's rollout
    phi_T: float
    distance_m: float  # torso to target at T
    iterations: int
    seconds: float
    message: str


@dataclasses.dataclass(frozen=True)
class Result:
    case: int
    T: int
    rows: tuple[Row, ...]
    J_fh: float
    J_ls_best: float
    passed: bool

    def as_dict(self) -> dict:
        return dict(case=self.case, T=self.T, rows=[dataclasses.asdict(r) for r in self.rows],
                    J_fh=self.J_fh, J_ls_best=self.J_ls_best, passed=self.passed)


def _evaluate(system, us: np.ndarray) -> tuple[float, float]:
    """(J_T, phi(x_T)) of us [T, m] by freehorizon's own rollout."""
    T = us.shape[0]
    r = system.backend(T).rollout(system.x0, us, T, 1.0)
    return float(r.running + r.phi), float(r.phi)


def _row(system, name: str, us: np.ndarray, iterations: int, seconds: float, message: str) -> Row:
    J, phi = _evaluate(system, us)
    return Row(name, J, phi, float(np.sqrt(2 * phi / (2 * system.M / fish_module.RADIUS**2))), iterations, seconds, message)


def _least_squares(system, residual: ShootingResidual, us0: np.ndarray, max_iter: int) -> tuple[np.ndarray, int, float]:
    T, m = us0.shape
    lo = np.tile(system.u_min, T)[:, None]
    hi = np.tile(system.u_max, T)[:, None]
    t0 = time.perf_counter()
    x, trace = minimize.least_squares(us0.reshape(-1, 1), residual, bounds=(lo, hi), max_iter=max_iter,
                                      verbose=minimize.Verbosity.SILENT)
    return np.asarray(x).reshape(T, m), len(trace), time.perf_counter() - t0


def run(case: int, T: int | None, result: Path | None, max_iter: int, threads: int, append: bool) -> Result:
    system = fish_module.fish(case, substeps=5, squash=False, threads=threads)
    if result is not None:
        payload = json.loads(Path(result).read_text())
        us_fh = np.asarray(payload["us"], dtype=np.float64)
        T = us_fh.shape[0]
        at_T = [r for r in payload["grid"] + payload["exact"] if r["T"] == T][-1]  # the horizon's row (its last pass)
        fh_row = _row(system, f"freehorizon (sweep, {Path(result).parent.name})", us_fh, int(at_T["iterations"]),
                      float(payload["seconds"]), str(at_T["status"]))
    else:
        T = 130 if T is None else T
        t0 = time.perf_counter()
        sol = system.solve(T, options=SweepConfig().options())
        us_fh = np.asarray(sol.us)
        fh_row = _row(system, "freehorizon (cold, gait seed)", us_fh, sol.iterations, time.perf_counter() - t0,
                      sol.status.name)
    residual = ShootingResidual(system, T, threads)
    seed = np.clip(system.guess(T), system.u_min, system.u_max)
    J_check = 0.5 * float(np.sum(residual(us_fh.reshape(-1, 1)) ** 2))
    if abs(J_check - fh_row.J_T) > 1e-8 * (1 + fh_row.J_T):
        raise RuntimeError(f"the residual's J_T {J_check!r} is not freehorizon's {fh_row.J_T!r}: not the same problem")
    rows = [fh_row]
    for name, us0 in (("least_squares from the seed", seed), ("least_squares from freehorizon's plan", us_fh)):
        us, iters, secs = _least_squares(system, residual, us0, max_iter)
        rows.append(_row(system, name, us, iters, secs, ""))
    J_ls = min(r.J_T for r in rows[1:])
    passed = fh_row.J_T <= (1 + TOLERANCE) * J_ls
    table = markdown_table(["plan", "J_T", "phi(x_T)", "distance (m)", "iterations", "seconds", "iLQR status"],
                           [(r.plan, r.J_T, r.phi_T, r.distance_m, r.iterations, r.seconds, r.message) for r in rows])
    report(f"Fish case {case}: freehorizon vs mujoco.minimize.least_squares at T = {T}", table, notes=[
        f"check J_fh <= {1 + TOLERANCE:g} min J_ls: {fh_row.J_T:.6g} vs {J_ls:.6g}: {'passed' if passed else 'FAILED'}",
        f"least_squares: box [-1, 1], finite-difference Jacobian of the shooting residual ({T * system.control_dim} "
        f"controls), {residual.evaluations} rollouts by mujoco.rollout on {threads} threads",
    ], append=append)
    return Result(case, T, tuple(rows), fh_row.J_T, J_ls, passed)


def main(argv=None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--case", type=int, default=1, choices=(1, 2))
    ap.add_argument("--T", type=int, default=None, help="horizon (default 130) when no --result is given")
    ap.add_argument("--result", type=Path, default=None, help="a sweep's result.json: its plan at T* is checked")
    ap.add_argument("--max-iter", type=int, default=100, help="least_squares iterations")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    run_with_json(a.json, lambda: run(a.case, a.T, a.result, a.max_iter, a.threads, not a.no_append))


if __name__ == "__main__":
    main()
