import os

import jax

jax.config.update("jax_enable_x64", True)
# The CLI keeps compiled programs on disk by default; tests must not write to the user's home.
os.environ.setdefault("FREEHORIZON_CACHE_DIR", "")

import pytest  # noqa: E402

import freehorizon as fh  # noqa: E402
from freehorizon.systems.car import car  # noqa: E402

CAR_T_MAX = 100


@pytest.fixture(scope="session")
def car1_search():
    return fh.first_hitting_time(car(1), CAR_T_MAX, stop_at_hit=False)


@pytest.fixture(scope="session")
def car2_search():
    return fh.first_hitting_time(car(2), CAR_T_MAX, stop_at_hit=False)


@pytest.fixture(scope="session")
def car1_solution(car1_search):
    return car1_search.solution
