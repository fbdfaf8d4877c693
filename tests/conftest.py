import os

import jax

jax.config.update("jax_enable_x64", True)
# The CLI keeps compiled programs on disk by default; tests must not write to the user's home.
os.environ.setdefault("FREEHORIZON_CACHE_DIR", "")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

import freehorizon as fh  # noqa: E402
from freehorizon.systems.car import car  # noqa: E402

CAR_T_MAX = 100

# The integration tier (marker `integration`: CI runs it, the default run does not): modules that
# drive subprocesses, the CLI, kills and faults, the documentation site, `reproduce --quick`,
# the benchmarks and their peers (crocoddyl, CasADi), or many searches of the library end to end
# (batches of car starts, grids, rules on several starts, MPC re-solves, MuJoCo sweeps).
INTEGRATION = {
    # subprocesses, the CLI, kills and faults, the docs site, reproduce, benchmarks and peers
    "test_batch_run", "test_benchmarks_smoke", "test_box_benchmarks_smoke", "test_cache", "test_car_resume",
    "test_checkpoint", "test_cli", "test_cli_limits", "test_docs", "test_faults", "test_report", "test_reproduce",
    "test_tutorial", "test_xla_loops",
    # many searches end to end
    "test_batch", "test_car_grid", "test_local_optima", "test_mpc_policy", "test_mujoco_convergence",
    "test_search_speed", "test_car", "test_limits",
    # child processes: resume after kills, two processes on one folder, a non-editable install
    "test_resume", "test_cli_folders",
    # NaN and overflow dynamics under every rule: searches to T = 10 from several starts
    "test_nan_dynamics",
}
# ... and single tests of fast modules that solve long car or cart-pole horizons many times over
INTEGRATION_TESTS = {
    "test_fingerprint::test_euler_closures_differ_under_a_normal_install",
    "test_fingerprint::test_the_same_user_model_has_one_fingerprint_in_every_process",
    "test_anderson::test_jax_system_reaches_the_same_optimum_with_acceleration",
    "test_box::test_car_with_an_active_steering_limit",
    "test_ilqr::test_a_sweep_is_bit_identical_in_any_padded_capacity",
    "test_ilqr::test_continuation_is_the_warm_start_without_relinearizing",
    "test_ilqr::test_kept_curvature_is_refreshed_when_convergence_slows",
    "test_ilqr::test_line_search_never_increases_the_cost",
    "test_ilqr::test_one_compilation_across_a_sweep",
    "test_ilqr::test_reused_curvature_reaches_the_same_optimum",
    "test_ilqr::test_sweep_compiles_one_program",
    "test_ilqr::test_trace_counts_line_search_trials",
    "test_program_cache::test_programs_are_dropped_before_the_mappings_reach_the_kernel_limit",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        if module in INTEGRATION or f"{module}::{item.originalname}" in INTEGRATION_TESTS:
            item.add_marker(pytest.mark.integration)

# Hypothesis profiles: "fast" for the default suite, "nightly" for `make nightly` (slow tests name it
# with @settings(settings.get_profile("nightly"))). Derandomized: CI draws the same examples every
# run; no example database is written. No deadline: the first example of a property compiles.
_COMMON = dict(derandomize=True, database=None, deadline=None, print_blob=True,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("fast", max_examples=30, **_COMMON)
settings.register_profile("nightly", max_examples=1000, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fast"))


@pytest.fixture(scope="session")
def car1_search():
    return fh.first_hitting_time(car(1), CAR_T_MAX, stop_at_hit=False)


@pytest.fixture(scope="session")
def car2_search():
    return fh.first_hitting_time(car(2), CAR_T_MAX, stop_at_hit=False)


@pytest.fixture(scope="session")
def car1_solution(car1_search):
    return car1_search.solution


@pytest.fixture(autouse=True)
def _no_compilation_cache_leaks():
    """Every test starts and ends with the on-disk compilation cache off: a test that turns it on
    (the CLI's callback, a tutorial block) must not leave later tests compiling into its folder."""
    from freehorizon import cache

    yield
    import jax as _jax

    if cache.active() is not None or _jax.config.jax_compilation_cache_dir:
        cache.disable()


@pytest.fixture(autouse=True)
def _mappings_stay_below_the_kernel_limit():
    """The suite compiles thousands of XLA programs in one process, most of them outside the
    solver's program cache (tests' own jitted helpers, eager ops): after each test the
    library's rule (freehorizon.ilqr.program.make_room) drops every compiled program once the
    process holds 30 % of vm.max_map_count mappings, so no compilation segfaults. Below the
    library's own 50 %: the drop falls between tests, never inside a test that counts its
    compilations."""
    yield
    from freehorizon.ilqr.program import make_room

    make_room(budget=0.3)
