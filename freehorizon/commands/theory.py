"""CLI: the theory checks (LQR-terminal systems, certificates, M -> 0, the discount).

    freehorizon solve pendulum [--start down|75deg] [--json] [--out DIR]
    freehorizon solve cartpole [--json] [--out DIR]
    freehorizon certify car --case 1 [--T-max 150] [--warm cold] [--every 5] [--window W] [--json] [--out DIR]
    freehorizon experiment discount [--n-grid 5] [--betas 1,0.999,0.99,0.97,0.95] [--json] [--out DIR]
    freehorizon experiment m-convergence [--cases 1,2] [--T-max 150] [--json] [--out DIR]

Each maps 1:1 onto one library call (:func:`freehorizon.experiments.theory.system_sweep`,
:func:`freehorizon.certify.certify`, :func:`~freehorizon.experiments.theory.discount_experiment`,
:func:`~freehorizon.experiments.theory.m_convergence_experiment`) and writes a results folder
(``result.json`` and PNG figures). Progress goes to stderr; ``--json`` prints one JSON object on stdout.
"""

from __future__ import annotations

import json
import pathlib
import time
from contextlib import contextmanager

import typer

from freehorizon.cli import certify_app, experiment_app, solve_app


@contextmanager
def _progress(total: int | None):
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(), console=Console(stderr=True))
    with bar:
        task = bar.add_task("starting", total=total)

        def note(*args) -> None:
            bar.advance(task)
            bar.update(task, description=" ".join(str(a) for a in args))

        yield note


def _finish(payload: dict, out: pathlib.Path, json_out: bool, summary: str) -> None:
    from freehorizon.experiments.theory import _jsonable

    payload = _jsonable(payload)
    payload.setdefault("files", []).append(str(out / "result.json"))
    (out / "result.json").write_text(json.dumps(payload, indent=2))
    if json_out:
        typer.echo(json.dumps(payload))
    else:
        typer.echo(summary)
        typer.echo(f"wrote {out}")


def _sweep_summary(sw) -> str:
    lines = [f"{sw.system}: x0 = {sw.x0}, reference T = {sw.T_ref} (phi = 0): {sw.J_ref:.6g} "
             f"(zero-control start: {sw.J_ref_cold:.6g})", "| T | transfer | LQR tail | total | phi(x_T) |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.T} | {r.transfer:.6g} | {r.tail:.4g} | {r.total:.6g} | {r.phi_T:.3g} |" for r in sw.rows]
    lines.append(f"shortest T with total within {sw.match_rtol:g} of the reference: {sw.T_short}")
    return "\n".join(lines)


def _solve_system(name: str, json_out: bool, out) -> None:
    from freehorizon.experiments import theory as th

    t0 = time.perf_counter()
    with _progress(None) as note:
        sw = th.system_sweep(name, progress=lambda T: note(f"T = {T}"))
    out = pathlib.Path(out or f"results/{name}")
    out.mkdir(parents=True, exist_ok=True)
    th.plot_lqr_sweep([sw], out / "sweep.png")
    payload = sw.as_dict()
    payload["wall_s"] = time.perf_counter() - t0
    payload["files"] = [str(out / "sweep.png")]
    _finish(payload, out, json_out, _sweep_summary(sw))


@solve_app.command("pendulum")
def solve_pendulum(
    start: str = typer.Option("down", help="Start: 'down' (hanging) or '75deg'."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/pendulum[-75deg])."),
) -> None:
    """Pendulum swing-up with the LQR terminal cost: T sweep, transfer + LQR tail vs the 150-step reference."""
    _solve_system("pendulum" if start == "down" else f"pendulum-{start}", json_out, out)


@solve_app.command("cartpole")
def solve_cartpole(
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/cartpole)."),
) -> None:
    """Cart-pole swing-up with the LQR terminal cost: T sweep, transfer + LQR tail vs the 150-step reference."""
    _solve_system("cartpole", json_out, out)


@certify_app.command("car")
def certify_car(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2."),
    T_max: int = typer.Option(150, "--T-max", help="Largest horizon of the sweep (also every fresh search's)."),
    T_min: int = typer.Option(1, "--T-min", help="First horizon of the sweep (M -> 0 needs 1)."),
    warm: str = typer.Option("cold", help="Rule of every horizon: 'cold' (zero controls) or 'previous'."),
    every: int = typer.Option(5, help="Bellman/CLF at k = 0, every, 2 every, ..., T* - 2."),
    window: int = typer.Option(None, help="Fresh searches start at T* - k - 1 - window (default: T = 1)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/certify-car-case<case>)."),
) -> None:
    """Bellman residual, CLF decrease, Lemma 2 and M -> 0 on the car's AC-OCP solution."""
    from freehorizon.certify import certify
    from freehorizon.experiments import theory as th
    from freehorizon.systems.car import car

    t0 = time.perf_counter()
    with _progress(None) as note:
        cert = certify(car(case), T_max, T_min=T_min, warm=warm, every=every, window=window, progress=note)
    out = pathlib.Path(out or f"results/certify-car-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    payload = cert.as_dict()
    payload["wall_s"] = time.perf_counter() - t0
    payload["files"] = []
    if cert.m_convergence is not None:
        th.plot_m_convergence({case: cert.m_convergence}, out / "m_convergence.png")
        payload["files"].append(str(out / "m_convergence.png"))
    lines = [f"car case {case}: T* = {cert.T_star}, J^M = {cert.J_M} (rule {cert.rule})"]
    for name in ("bellman", "clf", "hitting_time", "m_convergence"):
        rep = getattr(cert, name)
        lines.append(f"  {name}: {'-' if rep is None else ('PASS' if rep.passed else 'FAIL')}"
                     f"{'' if rep is None else ' - ' + rep.message}")
    _finish(payload, out, json_out, "\n".join(lines))


@experiment_app.command("discount")
def discount_command(
    betas: str = typer.Option("1,0.999,0.99,0.97,0.95", help="Discounts, comma separated."),
    n_grid: int = typer.Option(5, "--n-grid", help="Starts per axis (cost ~ n_grid^2 x len(betas) searches)."),
    extent: float = typer.Option(6.0, help="Offsets from the target span [-extent, extent] m."),
    heading: float = typer.Option(0.0, help="Heading theta of every start (rad)."),
    speed: float = typer.Option(0.0, help="Speed v of every start (m/s)."),
    T_max: int = typer.Option(120, "--T-max", help="Largest horizon."),
    grid_step: int = typer.Option(10, help="Horizon grid step (paper: 10)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/discount)."),
) -> None:
    """D-ACOCP on the car: which starts reach Omega_M within T_max, per beta (region of attraction)."""
    from freehorizon.experiments import theory as th

    bs = tuple(float(v) for v in betas.split(",") if v.strip())
    t0 = time.perf_counter()
    with _progress(len(bs) * n_grid) as note:
        res = th.discount_experiment(bs, n_grid=n_grid, extent=extent, heading=heading, speed=speed, T_max=T_max,
                                     grid_step=grid_step, progress=lambda b, i: note(f"beta = {b:g}, row {i}"))
    out = pathlib.Path(out or "results/discount")
    out.mkdir(parents=True, exist_ok=True)
    th.plot_discount(res, out / "discount.png")
    payload = res.as_dict()
    payload["wall_s"] = time.perf_counter() - t0
    payload["files"] = [str(out / "discount.png")]
    summary = "\n".join(f"beta = {b:g}: {res.reached[b]}/{res.n_starts} starts reach Omega_M by T = {res.T_max}"
                        for b in res.betas)
    _finish(payload, out, json_out, summary)


@experiment_app.command("m-convergence")
def m_convergence_command(
    cases: str = typer.Option("1,2", help="Car cases, comma separated."),
    Ms: str = typer.Option("1,0.3,0.1,0.03,0.01,0.003,0.001,0.0003", "--Ms", help="Terminal-set levels M."),
    T_max: int = typer.Option(150, "--T-max", help="Largest horizon of the sweep."),
    T_ref: int = typer.Option(500, "--T-ref", help="Reference horizon (phi = 0)."),
    warm: str = typer.Option("cold", help="Rule of every horizon: 'cold' or 'previous'."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/m-convergence)."),
) -> None:
    """Theorem 1 on the car: J^M(x0) for decreasing M against the horizon-500 reference."""
    from freehorizon.experiments import theory as th

    cs = tuple(int(v) for v in cases.split(",") if v.strip())
    ms = tuple(float(v) for v in Ms.split(",") if v.strip())
    t0 = time.perf_counter()
    with _progress(None) as note:
        reps = th.m_convergence_experiment(cs, Ms=ms, T_max=T_max, T_ref=T_ref, warm=warm,
                                           progress=lambda T, row: note(f"T = {T}"))
    out = pathlib.Path(out or "results/m-convergence")
    out.mkdir(parents=True, exist_ok=True)
    th.plot_m_convergence(reps, out / "m_convergence.png")
    payload = {"cases": {c: r for c, r in reps.items()}, "wall_s": time.perf_counter() - t0,
               "files": [str(out / "m_convergence.png")]}
    lines = []
    for c, r in reps.items():
        lines.append(f"case {c}: J* (T = {r.T_ref}) = {r.J_ref:.6g}")
        lines += [f"  M = {m:g}: T* = {t}, J^M = {j}, gap = {g}" for m, t, j, g in zip(r.M, r.T_star, r.J_M, r.gap)]
    _finish(payload, out, json_out, "\n".join(lines))
