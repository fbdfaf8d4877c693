"""The disturbance experiment: car case 1 or 2 under seeded process noise, ours vs MPC-N.

The plant adds noise to the model's step,

    x_{k+1} = f(x_k, u_k) + w_k,    w_k ~ N(0, diag(level * noise_scale)^2),

with ws [steps, n] drawn from ``default_rng([seed, level index, trial])``: the same draws for
every policy in a trial. Policies: ``ours`` (the plan T* on the 10-step grid, run as
:class:`~freehorizon.policy.Policy` with its feedback gains), ``ours-resolve`` (the same with
event-triggered re-solves, :class:`~freehorizon.policy.Resolve`) and ``MPC-N`` for N in
``horizons`` (:func:`freehorizon.mpc.run_mpc`). Each run is scored by J(steps) = sum_{k<steps} c +
phi(x_steps), its entry time into Omega_M = {phi <= M}, the fraction of the steps after entry
spent in Omega_M, phi at the end and its solver seconds; :class:`DisturbanceRow` summarizes the
trials of one (level, policy).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable

import numpy as np

from freehorizon._checks import as_vector, check_int, check_scalar
from freehorizon.experiments._common import check_car_case, counter
from freehorizon.experiments.mpc import check_horizons
from freehorizon.progress import Progress

if TYPE_CHECKING:  # JAX is imported once the arguments are checked
    from freehorizon.horizon import HorizonResult
    from freehorizon.policy import Resolve
    from freehorizon.problem import Problem
    from freehorizon.simulate import Trajectory

PLAN_GRID_STEP = 10  # the plan's T* and every re-solve's: the paper's 10-step grid
SAMPLE_KEYS = ("cost", "entry", "in_set", "seconds", "final_phi", "resolves", "failures")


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
    samples: dict  # (level, policy) -> dict of per-trial arrays, keyed by SAMPLE_KEYS

    def as_dict(self) -> dict:
        """What result.json holds: everything but the per-trial samples."""
        return dict(case=self.case, levels=self.levels, noise_scale=self.noise_scale, trials=self.trials,
                    seed=self.seed, steps=self.steps, nominal_cost=self.nominal_cost, rows=self.rows)


@dataclasses.dataclass(frozen=True)
class _Run:
    """One policy's run in one trial: its trajectory, re-solves and re-solves that missed Omega_M."""

    name: str
    trajectory: Trajectory
    resolves: int
    failures: int


@dataclasses.dataclass(frozen=True)
class DisturbanceSettings:
    """The checked arguments of :func:`disturbance` (made by :func:`settings`)."""

    case: int
    levels: tuple[float, ...]
    trials: int
    seed: int
    steps: int
    horizons: tuple[int, ...]
    noise_scale: tuple[float, ...]
    drift_tol: float
    max_resolves: int


def settings(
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
) -> DisturbanceSettings:
    """Check :func:`disturbance`'s arguments (each error names its argument; JAX is not imported).

    levels: noise standard deviations per step, finite and >= 0 (m, m, rad, m/s times
    ``noise_scale`` [4]); Omega_M is about 0.01 m and 0.1 m/s wide, so 1e-3 .. 1e-2 spans
    "mostly inside" to "mostly outside". trials: seeded trials per level, >= 1. seed: the base
    of the trial draws (:func:`noise`). steps: the run length, >= 1. horizons: MPC horizons N.
    drift_tol (> 0), max_resolves: the re-solve rule of ``ours-resolve``
    (``Resolve(drift_tol=..., T_max=steps, max_resolves=...)`` on the plan's grid).
    """
    levels = tuple(check_scalar(v, "levels", nonnegative=True) for v in levels)
    if not levels:
        raise ValueError("`levels` must hold at least one noise deviation >= 0.")
    scale = as_vector(noise_scale, "noise_scale", size=4)
    drift_tol = check_scalar(drift_tol, "drift_tol", positive=True)
    return DisturbanceSettings(check_car_case(case), levels, check_int(trials, "trials", min=1),
                               check_int(seed, "seed", min=0), check_int(steps, "steps"), check_horizons(horizons),
                               tuple(float(v) for v in scale), drift_tol, check_int(max_resolves, "max_resolves", min=0))


def disturbance(case: int | DisturbanceSettings = 1, *, progress: Progress | None = None,
                **arguments) -> DisturbanceResult:
    """Process-noise experiment on car case 1 or 2 (module docstring).

    ``case`` and ``arguments`` are :func:`settings`' (checked before anything is solved), or
    ``case`` is the :class:`DisturbanceSettings` it returned. progress: one event (stage
    "disturbance") as the plan and each run start.
    """
    from freehorizon.horizon import Rule, first_hitting_time
    from freehorizon.policy import Resolve
    from freehorizon.systems import car as car_system

    s = case if isinstance(case, DisturbanceSettings) else settings(case, **arguments)
    case, levels, trials, seed, steps, horizons = s.case, s.levels, s.trials, s.seed, s.steps, s.horizons
    problem = car_system.car(case)
    scale = np.asarray(s.noise_scale)
    plan_rule = Rule(grid_step=PLAN_GRID_STEP)
    note = counter(progress, "disturbance", 1 + len(levels) * trials * (2 + len(horizons)))
    note("plan")
    plan = first_hitting_time(problem, steps, rule=plan_rule)
    resolve = Resolve(on_exit=True, drift_tol=s.drift_tol, T_max=steps, rule=plan_rule, max_resolves=s.max_resolves)
    samples: dict = {}
    rows = []
    for li, level in enumerate(levels):
        per: dict[str, dict[str, list]] = {}
        for trial in range(trials):
            ws = noise(seed, li, trial, level, scale, steps)
            tag = f"level {level:g} trial {trial + 1}/{trials}"
            for run in _trial_runs(problem, plan, resolve, horizons, steps, ws, lambda name: note(f"{tag} {name}")):
                _record(per.setdefault(run.name, {key: [] for key in SAMPLE_KEYS}), run)
        for name, lists in per.items():
            arr = {key: np.asarray(v, dtype=np.float64) for key, v in lists.items()}
            samples[(float(level), name)] = arr
            rows.append(_summary(float(level), name, arr, trials))
    note("done")
    return DisturbanceResult(
        case, tuple(float(v) for v in levels), tuple(float(s) for s in scale), trials, seed, steps,
        plan.J_M, tuple(rows), samples,
    )


def noise(seed: int, level_index: int, trial: int, level: float, scale: np.ndarray, steps: int) -> np.ndarray:
    """ws [steps, n] = level * scale * N(0, I), drawn from ``default_rng([seed, level_index, trial])``."""
    rng = np.random.default_rng([seed, level_index, trial])
    return float(level) * scale * rng.standard_normal((steps, scale.shape[0]))


def _trial_runs(problem: Problem, plan: HorizonResult, resolve: Resolve, horizons, steps: int, ws: np.ndarray,
                note: Callable[[str], None]) -> list[_Run]:
    """Every policy of one trial on the same noise ws [steps, n]; ``note(name)`` as each starts."""
    from freehorizon.mpc import run_mpc
    from freehorizon.policy import Policy
    from freehorizon.simulate import simulate

    runs = []
    for name, extra in (("ours", {}), ("ours-resolve", {"resolve": resolve})):
        note(name)
        policy = Policy.from_horizon(problem, plan, **extra)
        traj = simulate(problem, policy, steps, ws=ws)
        events = policy.events
        runs.append(_Run(name, traj, len(events), sum(e.T_star is None for e in events)))
    for N in horizons:
        note(f"MPC-{N}")
        runs.append(_Run(f"MPC-{N}", run_mpc(problem, N, steps, ws=ws).trajectory, 0, 0))
    return runs


def _record(lists: dict[str, list], run: _Run) -> None:
    """Append one run's scores to the per-trial lists (NaN for an entry that never happened)."""
    traj = run.trajectory
    entry = traj.entry_time()
    frac = traj.fraction_in_set_after(entry)
    lists["cost"].append(traj.cost_to(traj.steps))
    lists["entry"].append(np.nan if entry is None else entry)
    lists["in_set"].append(np.nan if frac is None else frac)
    lists["seconds"].append(traj.seconds_until(None))
    lists["final_phi"].append(float(traj.phi[-1]))
    lists["resolves"].append(run.resolves)
    lists["failures"].append(run.failures)


def _summary(level: float, name: str, arr: dict[str, np.ndarray], trials: int) -> DisturbanceRow:
    """The row of one (level, policy) from its per-trial arrays [trials]."""
    entries = arr["entry"][np.isfinite(arr["entry"])]
    fracs = arr["in_set"][np.isfinite(arr["in_set"])]
    return DisturbanceRow(
        level=level,
        policy=name,
        trials=trials,
        cost_mean=float(np.mean(arr["cost"])),
        cost_std=float(np.std(arr["cost"])),
        reached=int(np.sum(np.isfinite(arr["entry"]))),
        entry_mean=float(np.mean(entries)) if entries.size else None,
        entry_std=float(np.std(entries)) if entries.size else None,
        in_set_mean=float(np.mean(fracs)) if fracs.size else None,
        final_phi_median=float(np.median(arr["final_phi"])),
        seconds_mean=float(np.mean(arr["seconds"])),
        resolves=float(np.mean(arr["resolves"])),
        resolve_failures=float(np.mean(arr["failures"])),
    )


def disturbance_markdown(result: DisturbanceResult) -> str:
    """One table row per (level, policy): J(steps), entries, time in Omega_M, solver seconds, re-solves."""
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
    """The rows as CSV, one column per :class:`DisturbanceRow` field (empty for None)."""
    rows = [dataclasses.asdict(r) for r in result.rows]
    keys = list(rows[0])
    out = [",".join(keys)]
    for r in rows:
        out.append(",".join("" if r[k] is None else str(r[k]) for k in keys))
    return "\n".join(out) + "\n"
