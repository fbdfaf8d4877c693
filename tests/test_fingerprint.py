"""The fingerprint follows what the dynamics read and run: module attributes, class attributes,
the helper methods a ``__call__`` calls, and freehorizon's own closures whatever the install mode.

A fingerprint keys checkpoints, map stores and compiled programs: two models it cannot tell
apart share stored results, so each test edits one thing the model reads and requires another
fingerprint, and requires the same one again for the same model (no false refusal).
"""

import functools
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import pytest

import freehorizon
from freehorizon import _fingerprint_names
from freehorizon.fingerprint import fingerprint
from freehorizon.integrators import euler

ROOT = Path(__file__).resolve().parents[1]

PARAMS = "L = 2.0\n\ndef gain(u):\n    return 3.0 * u\n"
MODEL = textwrap.dedent("""\
    import jax.numpy as jnp

    import fp_user_params as params


    def ode(x, u):
        return jnp.stack([x[1], params.gain(u[0]) / params.L])


    class Pendulum:
        L = 1.5

        def __call__(self, x, u):
            return x + 0.1 * self.rate(x, u)

        def rate(self, x, u):
            return jnp.stack([x[1], u[0] / self.L])
    """)


@pytest.fixture
def user_model(tmp_path, monkeypatch):
    """The user's own modules: ``fp_user_model`` reads ``params.L`` and calls ``params.gain``."""
    (tmp_path / "fp_user_params.py").write_text(PARAMS)
    (tmp_path / "fp_user_model.py").write_text(MODEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in ("fp_user_params", "fp_user_model"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    import fp_user_model

    return fp_user_model


def test_a_module_attribute_the_dynamics_read_is_part_of_the_fingerprint(user_model, monkeypatch):
    params = sys.modules["fp_user_params"]
    before = fingerprint(euler(user_model.ode, 0.1, 10))
    assert fingerprint(euler(user_model.ode, 0.1, 10)) == before  # the same model: the same key
    monkeypatch.setattr(params, "L", 3.0)
    assert fingerprint(euler(user_model.ode, 0.1, 10)) != before
    monkeypatch.setattr(params, "L", 2.0)
    assert fingerprint(euler(user_model.ode, 0.1, 10)) == before
    monkeypatch.setattr(params, "gain", lambda u: 4.0 * u)  # a helper function of the module
    assert fingerprint(euler(user_model.ode, 0.1, 10)) != before


def test_a_class_attribute_and_a_helper_method_are_part_of_the_fingerprint(user_model, monkeypatch):
    Pendulum = user_model.Pendulum
    before = fingerprint(Pendulum())
    assert fingerprint(Pendulum()) == before
    monkeypatch.setattr(Pendulum, "L", 2.5)  # self.L read from the class
    assert fingerprint(Pendulum()) != before
    monkeypatch.setattr(Pendulum, "L", 1.5)
    assert fingerprint(Pendulum()) == before
    monkeypatch.setattr(Pendulum, "rate", lambda self, x, u: jnp.stack([x[1], -u[0]]))  # what __call__ calls
    assert fingerprint(Pendulum()) != before


def _ode_a(x, u):
    return jnp.stack([x[1], u[0]])


def _ode_b(x, u):
    return jnp.stack([x[1], -u[0]])


def _euler_keys(ode_a, ode_b) -> list[str]:
    return [fingerprint(euler(o, dt, n)) for o, dt, n in ((ode_a, 0.1, 100), (ode_b, 0.1, 100), (ode_a, 0.05, 100),
                                                          (ode_a, 0.1, 10))]


def test_euler_closures_differ_by_ode_step_and_substeps():
    keys = _euler_keys(_ode_a, _ode_b)
    assert len(set(keys)) == 4
    assert _euler_keys(_ode_a, _ode_b) == keys


def test_euler_closures_differ_when_freehorizon_lies_among_the_libraries(monkeypatch):
    """freehorizon in site-packages (as ``pip install .`` puts it) is still walked."""
    monkeypatch.setattr(_fingerprint_names, "_LIBRARY_ROOTS",
                        _fingerprint_names._LIBRARY_ROOTS + (str(Path(freehorizon.__file__).parents[1]) + os.sep,))
    _fingerprint_names.is_library.cache_clear()
    try:
        assert _fingerprint_names.is_library("jax")  # the roots still name the libraries
        keys = _euler_keys(_ode_a, _ode_b)
    finally:
        _fingerprint_names.is_library.cache_clear()
    assert len(set(keys)) == 4


EULER_SCRIPT = textwrap.dedent("""\
    import jax.numpy as jnp
    import freehorizon
    from freehorizon.fingerprint import fingerprint
    from freehorizon.integrators import euler

    def ode_a(x, u):
        return jnp.stack([x[1], u[0]])

    def ode_b(x, u):
        return jnp.stack([x[1], -u[0]])

    print(freehorizon.__file__)
    for o, dt, n in ((ode_a, 0.1, 100), (ode_b, 0.1, 100), (ode_a, 0.05, 100), (ode_a, 0.1, 10)):
        print(fingerprint(euler(o, dt, n)))
    """)


def test_euler_closures_differ_under_a_normal_install(tmp_path):
    """A virtual environment whose site-packages holds a copy of the package, as a non-editable
    ``pip install .`` leaves it (the system's packages visible for jax and numpy)."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    shutil.copytree(ROOT / "freehorizon", Path(site) / "freehorizon", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(python), "-c", EULER_SCRIPT], check=True, capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=120).stdout.split()
    assert Path(out[0]).resolve().is_relative_to(Path(site).resolve())  # the installed copy ran
    assert len(set(out[1:])) == 4


def test_the_same_user_model_has_one_fingerprint_in_every_process(user_model, tmp_path):
    here = [fingerprint(euler(user_model.ode, 0.1, 10)), fingerprint(user_model.Pendulum())]
    script = ("import fp_user_model as m\nfrom freehorizon.fingerprint import fingerprint\n"
              "from freehorizon.integrators import euler\n"
              "print(fingerprint(euler(m.ode, 0.1, 10)), fingerprint(m.Pendulum()))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]), PYTHONHASHSEED="7")
    out = subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True, env=env,
                         timeout=120).stdout.split()
    assert out == here


class _Slotted:
    __slots__ = ("a",)
    K = 2.0

    def __init__(self):
        self.a = 1.0

    def __call__(self, x):
        return self.a * self.K * x


class _Pair(NamedTuple):
    a: float
    b: float = 2.0


class _Cached:
    K = 2.0

    @functools.cached_property
    def gain(self):  # cached_property holds a lock: its function is what is hashed
        return 3.0 * self.K


@pytest.mark.parametrize("make", [_Slotted, lambda: _Pair(1.0), _Cached],
                         ids=["slots", "NamedTuple", "cached_property"])
def test_the_users_classes_of_every_kind_are_hashed_with_their_class_attributes(make, monkeypatch):
    def model(x):  # reads the class, as dynamics that build it would (a cell, or the global _Pair)
        return make()

    before, instance = fingerprint(model), fingerprint(make())
    assert (fingerprint(model), fingerprint(make())) == (before, instance)
    monkeypatch.setattr(type(make()), "K", 5.0, raising=False)  # a changed (or a new) class attribute
    assert fingerprint(model) != before and fingerprint(make()) != instance
