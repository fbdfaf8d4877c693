"""The paper's Table II (free final time vs MPC-N on the car) and a disturbance experiment.

Table II (:func:`table2`), for car case 1 or 2: each policy is run on the plant for ``steps``
steps (default 200) and scored, for T on the grid ``grid_step, 2 grid_step, ..., steps``, by

    J(T) = sum_{k<T} c(x_k, u_k) + phi(x_T)          (the paper's "cost of running it to T")

with the first entry time into Omega_M = {phi <= M} at 1-step resolution and on the grid (the
paper's transfer time), the time it *settles* (enters and never leaves again within the run),
and the solver time spent until entry. Policies:

* ``ours``: the paper's procedure, ``first_hitting_time(problem, steps, rule=Rule(grid_step=10))`` (T* on
  the 10-step grid), run as :class:`~freehorizon.policy.Policy` (plan + feedback gains, then the
  car's brake-to-stop terminal policy).
* ``ours-exact``: T* at 1-step resolution, ``first_hitting_time(problem, T_max, rule=Rule(T_min=10))``
  (the search starts at T = 10: a warm chain from T = 1 lands on a worse branch on case 1).
* ``MPC-N`` for N in ``horizons``: :func:`freehorizon.mpc.run_mpc`, every step solved to convergence.
* ``ours+MPC-20 after T*`` (not in the paper): the ``ours`` plan, then MPC-20 instead of braking.

The reference is ``reference_solve(problem, 500)`` (horizon 500, phi = 0), as in the paper.
Solver times exclude compilation, which is timed apart (``compile_seconds``): each AC-OCP search is
run twice and the second run is timed; MPC compiles in :meth:`~freehorizon.mpc.MPC.warmup`.

The disturbance experiment (:func:`disturbance`) adds seeded process noise to the plant,
``x_{k+1} = f(x_k, u_k) + w_k``, ``w_k ~ N(0, diag(level * noise_scale)^2)``, the same draws for
every policy in a trial, and compares ours (plan + feedback), ours with event-triggered re-solve
(:class:`~freehorizon.policy.Resolve`) and MPC-N: cost J(steps), entry time, the fraction of the
steps after entry spent in Omega_M, and solver seconds.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Callable

import numpy as np

from freehorizon.horizon import Rule, first_hitting_time, reference_solve
from freehorizon.mpc import MPC, run_mpc
from freehorizon.policy import Policy, Resolve
from freehorizon.progress import Progress, report
from freehorizon.simulate import Trajectory, simulate
from freehorizon.systems import car as car_system

# Paper, Table II: transfer time into Omega_M (steps, on the 10-step grid).
PAPER_TRANSFER_TIMES = {
    1: {"ours": 80, "MPC-20": 70, "MPC-40": 130, "MPC-80": 130},
    2: {"ours": 40, "MPC-20": 60, "MPC-40": 90, "MPC-80": 90},
}


@dataclasses.dataclass(frozen=True)
class PolicyRow:
    """One policy of Table II.

    costs [G], terminal [G]: J(T) and phi(x_T) on the grid. entry / entry_grid / settle: steps
    (None: never within the run). seconds_to_entry: solver seconds spent before the (1-step)
    entry, for ours the whole offline search; seconds_total: over the whole run (plus the search
    for ours). T_plan: the plan length T* for ours, None for MPC.
    """

    name: str
    T_plan: int | None
    entry: int | None
    entry_grid: int | None
    settle: int | None
    cost_final: float
    costs: tuple[float, ...]
    terminal: tuple[float, ...]
    seconds_to_entry: float
    seconds_total: float
    compile_seconds: float
    paper_transfer: int | None


@dataclasses.dataclass(frozen=True)
class Table2Result:
    case: int
    grid: tuple[int, ...]
    rows: tuple[PolicyRow, ...]
    reference_cost: float
    M: float
    trajectories: dict  # name -> Trajectory (not serialized)

    def as_dict(self) -> dict:
        """What result.json holds: everything but the trajectories."""
        return dict(case=self.case, grid=self.grid, M=self.M, reference_cost=self.reference_cost, rows=self.rows)


def _counter(progress: Progress | None, stage: str, total: int) -> Callable[[str], None]:
    """``note(info)``: one ProgressEvent of ``stage`` as each unit of work starts (done = units before it)."""
    done = itertools.count()

    def note(info: str) -> None:
        report(progress, stage, next(done), total, info)

    return note


def settle_time(traj: Trajectory) -> int | None:
    """The first T after which phi(x_t) <= M for every t >= T in the run (None if the run ends outside)."""
    inside = traj.phi <= traj.M
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return 0 if outside.size == 0 else int(outside[-1] + 1)


def _timed_search(search: Callable):
    t0 = time.perf_counter()
    search()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = search()
    seconds = time.perf_counter() - t0
    return result, seconds, max(first - seconds, 0.0)


def _row(name, traj: Trajectory, grid, *, T_plan, search_seconds, compile_seconds, paper) -> PolicyRow:
    entry = traj.entry_time()
    return PolicyRow(
        name=name,
        T_plan=T_plan,
        entry=entry,
        entry_grid=traj.entry_time(grid_step=grid[0]) if grid else None,
        settle=settle_time(traj),
        cost_final=traj.cost_to(traj.steps),
        costs=tuple(traj.cost_to(T) for T in grid),
        terminal=tuple(float(traj.phi[T]) for T in grid),
        seconds_to_entry=search_seconds + traj.seconds_until(entry),
        seconds_total=search_seconds + traj.seconds_until(None),
        compile_seconds=compile_seconds,
        paper_transfer=paper,
    )


def table2(
    case: int = 1,
    *,
    steps: int = 200,
    grid_step: int = 10,
    horizons: tuple[int, ...] = (20, 40, 80),
    T_max_exact: int = 150,
    T_min_exact: int = 10,
    reference_T: int = 500,
    terminal_mpc: int | None = 20,
    progress: Progress | None = None,
) -> Table2Result:
    """Reproduce Table II and Fig. 4 for car case 1 or 2 (module docstring).

    steps: run length, >= the largest grid T (paper: 200). grid_step: the scoring grid (paper: 10).
    horizons: MPC horizons N (paper: 20, 40, 80). T_max_exact, T_min_exact: the 1-step search
    range. reference_T: the infinite-horizon reference horizon (paper: 500). terminal_mpc: if not
    None, one more row, ``ours`` with MPC-``terminal_mpc`` as the terminal policy after T* (not in
    the paper: it shows what replanning inside Omega_M buys over braking). progress: one event
    (stage "table II") as each policy starts, one as the reference starts, one at the end.
    """
    if case not in PAPER_TRANSFER_TIMES:
        raise ValueError(f"`case` must be 1 or 2; got {case!r}")
    if steps < grid_step or grid_step < 1:
        raise ValueError(f"`steps` ({steps}) must be >= `grid_step` ({grid_step}) >= 1.")
    problem = car_system.car(case)
    paper = PAPER_TRANSFER_TIMES[case]
    grid = tuple(range(grid_step, steps + 1, grid_step))
    note = _counter(progress, "table II", 2 + len(horizons) + (terminal_mpc is not None) + 1)
    rows, trajs = [], {}

    searches = (
        ("ours", lambda: first_hitting_time(problem, steps, rule=Rule(grid_step=grid_step))),
        ("ours-exact", lambda: first_hitting_time(problem, T_max_exact, rule=Rule(T_min=T_min_exact))),
    )
    plans = {}
    for name, search in searches:
        note(name)
        result, seconds, compile_s = _timed_search(search)
        plans[name] = (result, seconds)
        traj = simulate(problem, Policy.from_horizon(problem, result), steps)
        trajs[name] = traj
        rows.append(
            _row(name, traj, grid, T_plan=result.T_star, search_seconds=seconds, compile_seconds=compile_s,
                 paper=paper.get(name))
        )
    for N in horizons:
        name = f"MPC-{N}"
        note(name)
        res = run_mpc(problem, N, steps)
        trajs[name] = res.trajectory
        rows.append(
            _row(name, res.trajectory, grid, T_plan=None, search_seconds=0.0,
                 compile_seconds=res.compile_seconds, paper=paper.get(name))
        )
    if terminal_mpc is not None:
        name = f"ours+MPC-{terminal_mpc} after T*"
        note(name)
        result, seconds = plans["ours"]
        terminal = MPC(problem, terminal_mpc)
        compile_s = terminal.warmup(result.solution.xs[-1])
        traj = simulate(problem, Policy.from_horizon(problem, result, terminal=terminal), steps)
        trajs[name] = traj
        rows.append(
            _row(name, traj, grid, T_plan=result.T_star, search_seconds=seconds, compile_seconds=compile_s, paper=None)
        )
    note("reference")
    reference = reference_solve(problem, reference_T)
    note("done")
    return Table2Result(case, grid, tuple(rows), reference.total_cost, problem.M, trajs)


def _fmt(v, spec=".2f", none="never") -> str:
    if v is None:
        return none
    return format(v, spec) if isinstance(v, float) else str(v)


def table2_markdown(result: Table2Result) -> str:
    """Table II as Markdown: the paper's transfer time beside ours, costs, solver seconds."""
    lines = [
        f"Car case {result.case}, M = {result.M}; reference (T = 500, phi = 0): {result.reference_cost:.3f}",
        "",
        "| policy | T* of plan | paper transfer (grid) | transfer, grid | first entry, 1-step | settles | "
        f"J({result.grid[-1]}) | solver s to entry | solver s total | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        lines.append(
            f"| {r.name} | {_fmt(r.T_plan, none='-')} | {_fmt(r.paper_transfer, none='-')} | {_fmt(r.entry_grid)} | {_fmt(r.entry)} | "
            f"{_fmt(r.settle)} | {r.cost_final:.3f} | {r.seconds_to_entry:.2f} | {r.seconds_total:.2f} | "
            f"{r.compile_seconds:.1f} |"
        )
    lines += ["", "J(T) = sum_{k<T} c + phi(x_T) on the grid:", ""]
    lines.append("| T | " + " | ".join(r.name for r in result.rows) + " |")
    lines.append("|---|" + "---|" * len(result.rows))
    for i, T in enumerate(result.grid):
        lines.append(f"| {T} | " + " | ".join(f"{r.costs[i]:.3f}" for r in result.rows) + " |")
    return "\n".join(lines) + "\n"


def table2_csv(result: Table2Result) -> str:
    """One row per (policy, T): policy, T, J(T), phi(x_T), entry, entry_grid, settle, paper_transfer."""
    out = ["policy,T,J_T,phi_T,entry,entry_grid,settle,paper_transfer,seconds_to_entry,seconds_total"]
    for r in result.rows:
        for i, T in enumerate(result.grid):
            out.append(
                f"{r.name},{T},{r.costs[i]:.9g},{r.terminal[i]:.9g},{_fmt(r.entry)},{_fmt(r.entry_grid)},"
                f"{_fmt(r.settle)},{_fmt(r.paper_transfer)},{r.seconds_to_entry:.4f},{r.seconds_total:.4f}"
            )
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- disturbance


@dataclasses.dataclass(frozen=True)
class DisturbanceRow:
    """Summary over trials of one (noise level, policy): means and standard deviations.

    reached: trials that entered Omega_M. entry_mean: mean entry step over those. in_set: mean
    fraction of the steps after entry with phi <= M. resolves / resolve_failures: mean re-solves
    per trial and mean re-solves that did not reach Omega_M (ours-resolve only).
    """

    level: float
    policy: str
    trials: int
    cost_mean: float
    cost_std: float
    reached: int
    entry_mean: float | None
    entry_std: float | None
    in_set_mean: float | None
    final_phi_median: float
    seconds_mean: float
    resolves: float
    resolve_failures: float


@dataclasses.dataclass(frozen=True)
class DisturbanceResult:
    case: int
    levels: tuple[float, ...]
    noise_scale: tuple[float, ...]
    trials: int
    seed: int
    steps: int
    nominal_cost: float
    rows: tuple[DisturbanceRow, ...]
    samples: dict  # (level, policy) -> dict of per-trial arrays (cost, entry, in_set, seconds)

    def as_dict(self) -> dict:
        """What result.json holds: everything but the per-trial samples."""
        return dict(case=self.case, levels=self.levels, noise_scale=self.noise_scale, trials=self.trials,
                    seed=self.seed, steps=self.steps, nominal_cost=self.nominal_cost, rows=self.rows)


def disturbance(
    case: int = 1,
    *,
    levels: tuple[float, ...] = (1e-3, 3e-3),
    trials: int = 20,
    seed: int = 0,
    steps: int = 200,
    horizons: tuple[int, ...] = (20, 40, 80),
    noise_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0),
    drift_tol: float = 0.1,
    max_resolves: int = 5,
    progress: Progress | None = None,
) -> DisturbanceResult:
    """Process-noise experiment on car case 1 or 2 (module docstring).

    levels: noise standard deviations per step (m, m, rad, m/s times ``noise_scale``); Omega_M is
    about 0.01 m and 0.1 m/s wide, so 1e-3 .. 1e-2 spans "mostly inside" to "mostly outside".
    trials: >= 1 (the issue asks for >= 20; tests use 1-2). seed: the trial draws are
    ``default_rng([seed, level index, trial])``. drift_tol, max_resolves: the re-solve rule of
    ``ours-resolve`` (``Resolve(drift_tol=..., rule=Rule(grid_step=10), T_max=steps)``, sharing the plan's
    compiled program).
    """
    if trials < 1:
        raise ValueError(f"`trials` must be >= 1; got {trials}")
    problem = car_system.car(case)
    n = problem.state_dim
    scale = np.asarray(noise_scale, dtype=np.float64)
    if scale.shape != (n,):
        raise ValueError(f"`noise_scale` must have {n} entries; got {scale.shape}")
    note = _counter(progress, "disturbance", 1 + len(levels) * trials * (2 + len(horizons)))
    note("plan")
    plan = first_hitting_time(problem, steps, rule=Rule(grid_step=10))
    rule = Resolve(on_exit=True, drift_tol=drift_tol, T_max=steps, rule=Rule(grid_step=10), max_resolves=max_resolves)
    policies: dict[str, Callable[[], Callable]] = {
        "ours": lambda: Policy.from_horizon(problem, plan),
        "ours-resolve": lambda: Policy.from_horizon(problem, plan, resolve=rule),
    }
    samples: dict = {}
    rows = []
    for li, level in enumerate(levels):
        per: dict[str, dict[str, list]] = {}
        for trial in range(trials):
            rng = np.random.default_rng([seed, li, trial])
            ws = float(level) * scale * rng.standard_normal((steps, n))
            runs = []
            for name, make in policies.items():
                note(f"level {level:g} trial {trial + 1}/{trials} {name}")
                pol = make()
                traj = simulate(problem, pol, steps, ws=ws)
                events = pol.events
                runs.append((name, traj, len(events), sum(e.T_star is None for e in events)))
            for N in horizons:
                note(f"level {level:g} trial {trial + 1}/{trials} MPC-{N}")
                runs.append((f"MPC-{N}", run_mpc(problem, N, steps, ws=ws).trajectory, 0, 0))
            for name, traj, n_res, n_fail in runs:
                d = per.setdefault(name, dict(cost=[], entry=[], in_set=[], seconds=[], final_phi=[], resolves=[], failures=[]))
                entry = traj.entry_time()
                d["cost"].append(traj.cost_to(traj.steps))
                d["entry"].append(np.nan if entry is None else entry)
                frac = traj.fraction_in_set_after(entry)
                d["in_set"].append(np.nan if frac is None else frac)
                d["seconds"].append(traj.seconds_until(None))
                d["final_phi"].append(float(traj.phi[-1]))
                d["resolves"].append(n_res)
                d["failures"].append(n_fail)
        for name, d in per.items():
            arr = {k: np.asarray(v, dtype=np.float64) for k, v in d.items()}
            samples[(float(level), name)] = arr
            reached = int(np.sum(np.isfinite(arr["entry"])))
            entries = arr["entry"][np.isfinite(arr["entry"])]
            fracs = arr["in_set"][np.isfinite(arr["in_set"])]
            rows.append(
                DisturbanceRow(
                    level=float(level),
                    policy=name,
                    trials=trials,
                    cost_mean=float(np.mean(arr["cost"])),
                    cost_std=float(np.std(arr["cost"])),
                    reached=reached,
                    entry_mean=float(np.mean(entries)) if entries.size else None,
                    entry_std=float(np.std(entries)) if entries.size else None,
                    in_set_mean=float(np.mean(fracs)) if fracs.size else None,
                    final_phi_median=float(np.median(arr["final_phi"])),
                    seconds_mean=float(np.mean(arr["seconds"])),
                    resolves=float(np.mean(arr["resolves"])),
                    resolve_failures=float(np.mean(arr["failures"])),
                )
            )
    note("done")
    return DisturbanceResult(
        case, tuple(float(v) for v in levels), tuple(float(s) for s in scale), trials, seed, steps,
        plan.J_M, tuple(rows), samples,
    )


def disturbance_markdown(result: DisturbanceResult) -> str:
    lines = [
        f"Car case {result.case}, {result.trials} trials per level, {result.steps} steps, seed {result.seed}; "
        f"noise w_k ~ N(0, (level * {list(result.noise_scale)})^2) per step; noise-free J^M = {result.nominal_cost:.3f}",
        "",
        f"| level | policy | J({result.steps}) mean +- std | reached | entry mean +- std | in Omega_M after entry | "
        "median final phi | solver s / trial | re-solves / trial (failed) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        entry = "never" if r.entry_mean is None else f"{r.entry_mean:.1f} +- {r.entry_std:.1f}"
        in_set = "-" if r.in_set_mean is None else f"{100 * r.in_set_mean:.0f} %"
        res = f"{r.resolves:.1f} ({r.resolve_failures:.1f})" if r.policy == "ours-resolve" else "-"
        lines.append(
            f"| {r.level:g} | {r.policy} | {r.cost_mean:.3f} +- {r.cost_std:.3f} | {r.reached}/{r.trials} | {entry} | "
            f"{in_set} | {r.final_phi_median:.3g} | {r.seconds_mean:.2f} | {res} |"
        )
    return "\n".join(lines) + "\n"


def disturbance_csv(result: DisturbanceResult) -> str:
    rows = [dataclasses.asdict(r) for r in result.rows]
    keys = list(rows[0])
    out = [",".join(keys)]
    for r in rows:
        out.append(",".join("" if r[k] is None else str(r[k]) for k in keys))
    return "\n".join(out) + "\n"
