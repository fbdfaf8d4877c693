"""CLI: the theory checks (LQR-terminal systems, certificates, M -> 0, the discount).

    freehorizon solve pendulum [--start down|75deg] [--x0 THETA,OMEGA] [--json] [--out DIR]
    freehorizon solve cartpole [--x0 P,V,THETA,OMEGA] [--json] [--out DIR]
    freehorizon certify car --case 1 [--t-max 150] [--warm cold] [--every 5] [--window W] [--json] [--out DIR]
    freehorizon experiment discount [--n-grid 5] [--betas 1,0.999,0.99,0.97,0.95] [--json] [--out DIR]
    freehorizon experiment m-convergence [--cases 1,2] [--t-max 150] [--json] [--out DIR]

Each maps 1:1 onto one experiment call (:func:`freehorizon.experiments.theory.system_sweep`,
:func:`~freehorizon.experiments.theory.certify_car`, :func:`~freehorizon.experiments.theory.discount_experiment`,
:func:`~freehorizon.experiments.theory.m_convergence_experiment`) and writes a results folder
(``result.json`` and PNG figures; checked before any work, ``result.json`` written last marks it
complete: :func:`freehorizon.commands._common.open_results`). Progress goes to stderr;
``--json`` prints one JSON object on stdout; each result carries its wall time (``wall_s``).
``--x0`` replaces a system's start (one finite number per state entry; the sweep's ``x0=``), and
the start is a setting of the folder.
"""

from __future__ import annotations

import pathlib

import typer

from freehorizon.commands._common import check_arg, comma_list, flags_named, open_results, parse_x0, rich_progress

# The state entries of each system's --x0 (the sweep's x0=).
STATES = {"pendulum": ("theta", "omega"), "cartpole": ("p", "v", "theta", "omega")}
# The flag of each argument of the experiments' settings (their errors name the flag).
CERTIFY_FLAGS = {"case": "--case", "T_max": "--t-max", "T_min": "--t-min", "warm": "--warm", "every": "--every",
                 "window": "--window"}
DISCOUNT_FLAGS = {"betas": "--betas", "n_grid": "--n-grid", "extent": "--extent", "heading": "--heading",
                  "speed": "--speed", "T_max": "--t-max", "grid_step": "--grid-step"}
M_CONVERGENCE_FLAGS = {"cases": "--cases", "Ms": "--Ms", "T_max": "--t-max", "T_ref": "--t-ref", "warm": "--warm"}


def _solve_system(name: str, json_out: bool, out, force: bool, x0: str | None = None) -> None:
    from freehorizon.experiments import theory as theory_experiment

    start = None if x0 is None else parse_x0(x0, STATES[name.split("-")[0]])
    settings = {"command": "solve", "system": name, **({} if start is None else {"x0": list(start)})}
    label = name if start is None else f"{name.split('-')[0]}-x0_" + "_".join(f"{v:g}" for v in start)
    folder = open_results(pathlib.Path(out or f"results/{label}"), settings, force=force)
    from freehorizon.report.plots import theory as theory_plots

    with rich_progress(transient=json_out) as progress:
        sw = theory_experiment.system_sweep(name, x0=start, progress=progress)
    with folder.staged() as staging:
        theory_plots.plot_lqr_sweep([sw], staging / "sweep.png")
    folder.finish(sw, folder.moved(["sweep.png"]), json_out, sw.summary())


def solve_pendulum(
    start: str = typer.Option("down", help="Start: 'down' (hanging) or '75deg'."),
    x0: str = typer.Option(None, "--x0", help="Start theta,omega (rad, rad/s; theta = 0 hanging) instead of --start."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/pendulum[-75deg])."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Pendulum swing-up with the LQR terminal cost: T sweep, transfer + LQR tail vs the 150-step reference."""
    check_arg(start in ("down", "75deg"), "--start", "be 'down' or '75deg'", start)  # the flag's words
    _solve_system("pendulum" if start == "down" else f"pendulum-{start}", json_out, out, force, x0)


def solve_cartpole(
    x0: str = typer.Option(None, "--x0", help="Start p,v,theta,omega (m, m/s, rad, rad/s; theta = pi hanging)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/cartpole)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Cart-pole swing-up with the LQR terminal cost: T sweep, transfer + LQR tail vs the 150-step reference."""
    _solve_system("cartpole", json_out, out, force, x0)


def certify_car(
    case: int = typer.Option(1, "--case", help="Car case 1 or 2."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon of the sweep (also every fresh search's)."),
    t_min: int = typer.Option(1, "--t-min", help="First horizon of the sweep (M -> 0 needs 1)."),
    warm: str = typer.Option("cold", help="Rule of every horizon: 'cold' (zero controls) or 'previous'."),
    every: int = typer.Option(5, help="Bellman/CLF at k = 0, every, 2 every, ..., T* - 2."),
    window: int = typer.Option(None, help="Fresh searches start at T* - k - 1 - window (default: T = 1)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/certify-car-case<case>)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Bellman residual, CLF decrease, Lemma 2 and M -> 0 on the car's AC-OCP solution."""
    from freehorizon.experiments import theory as theory_experiment

    with flags_named(CERTIFY_FLAGS):
        run = theory_experiment.certify_settings(case, T_max=t_max, T_min=t_min, warm=warm, every=every, window=window)
    folder = open_results(pathlib.Path(out or f"results/certify-car-case{run.case}"),
                          {"command": "certify car", "case": run.case, "t_max": run.T_max, "t_min": run.T_min,
                           "warm": run.warm, "every": run.every, "window": run.window}, force=force)
    from freehorizon.report.plots import theory as theory_plots

    with rich_progress(transient=json_out) as progress:
        cert = theory_experiment.certify_car(run, progress=progress)
    files = []
    if cert.certificates.m_convergence is not None:
        with folder.staged() as staging:
            theory_plots.plot_m_convergence({run.case: cert.certificates.m_convergence}, staging / "m_convergence.png")
        files = folder.moved(["m_convergence.png"])
    folder.finish(cert, files, json_out, cert.summary())


def discount_command(
    betas: str = typer.Option("1,0.999,0.99,0.97,0.95", help="Discounts, comma separated."),
    n_grid: int = typer.Option(5, "--n-grid", help="Starts per axis (cost ~ n_grid^2 x len(betas) searches)."),
    extent: float = typer.Option(6.0, help="Offsets from the target span [-extent, extent] m."),
    heading: float = typer.Option(0.0, help="Heading theta of every start (rad)."),
    speed: float = typer.Option(0.0, help="Speed v of every start (m/s)."),
    t_max: int = typer.Option(120, "--t-max", help="Largest horizon."),
    grid_step: int = typer.Option(10, help="Horizon grid step (paper: 10)."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/discount)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """D-ACOCP on the car: which starts reach Omega_M within T_max, per beta (region of attraction)."""
    from freehorizon.experiments import theory as theory_experiment

    with flags_named(DISCOUNT_FLAGS):
        run = theory_experiment.discount_settings(comma_list(betas, float, "betas"), n_grid=n_grid, extent=extent,
                                                  heading=heading, speed=speed, T_max=t_max, grid_step=grid_step)
    folder = open_results(pathlib.Path(out or "results/discount"),
                          {"command": "experiment discount", "betas": list(run.betas), "n_grid": run.n_grid,
                           "extent": run.extent, "heading": run.heading, "speed": run.speed, "t_max": run.T_max,
                           "grid_step": run.grid_step}, force=force)
    from freehorizon.report.plots import theory as theory_plots

    with rich_progress(transient=json_out) as progress:
        res = theory_experiment.discount_experiment(run, progress=progress)
    with folder.staged() as staging:
        theory_plots.plot_discount(res, staging / "discount.png")
    folder.finish(res, folder.moved(["discount.png"]), json_out, res.summary())


def m_convergence_command(
    cases: str = typer.Option("1,2", help="Car cases, comma separated."),
    Ms: str = typer.Option("1,0.3,0.1,0.03,0.01,0.003,0.001,0.0003", "--Ms", help="Terminal-set levels M."),
    t_max: int = typer.Option(150, "--t-max", help="Largest horizon of the sweep."),
    t_ref: int = typer.Option(500, "--t-ref", help="Reference horizon (phi = 0)."),
    warm: str = typer.Option("cold", help="Rule of every horizon: 'cold' or 'previous'."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    out: pathlib.Path = typer.Option(None, "--out", help="Results folder (default results/m-convergence)."),
    force: bool = typer.Option(False, "--force", help="Replace a results folder of other settings."),
) -> None:
    """Theorem 1 on the car: J^M(x0) for decreasing M against the horizon-500 reference."""
    from freehorizon.experiments import theory as theory_experiment

    with flags_named(M_CONVERGENCE_FLAGS):
        run = theory_experiment.m_convergence_settings(comma_list(cases, int, "cases"), Ms=comma_list(Ms, float, "Ms"),
                                                       T_max=t_max, T_ref=t_ref, warm=warm)
    folder = open_results(pathlib.Path(out or "results/m-convergence"),
                          {"command": "experiment m-convergence", "cases": list(run.cases), "Ms": list(run.Ms),
                           "t_max": run.T_max, "t_ref": run.T_ref, "warm": run.warm}, force=force)
    from freehorizon.report.plots import theory as theory_plots

    with rich_progress(transient=json_out) as progress:
        res = theory_experiment.m_convergence_experiment(run, progress=progress)
    with folder.staged() as staging:
        theory_plots.plot_m_convergence(res.cases, staging / "m_convergence.png")
    folder.finish(res, folder.moved(["m_convergence.png"]), json_out, res.summary())


def register(*, solve: typer.Typer, experiment: typer.Typer, certify: typer.Typer) -> None:
    """Add the theory commands to the command line's apps."""
    solve.command("pendulum")(solve_pendulum)
    solve.command("cartpole")(solve_cartpole)
    certify.command("car")(certify_car)
    experiment.command("discount")(discount_command)
    experiment.command("m-convergence")(m_convergence_command)
