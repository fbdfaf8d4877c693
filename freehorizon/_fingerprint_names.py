"""What :mod:`freehorizon.fingerprint` decides by name: library code, the user's classes, the names code reads.

A module is *library code* when it lives in the standard library or site-packages (jax, numpy,
mujoco), freehorizon itself excepted: library code is named with its version, never walked. A
class is *the user's* when it is neither a library's nor freehorizon's: its whole body is hashed.
"""

from __future__ import annotations

import collections
import dis
import functools
import importlib.metadata
import os
import sys
import sysconfig
import types

_LIBRARY_ROOTS = tuple(
    os.path.realpath(p) + os.sep
    for p in {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
)
_GLOBAL_OPS = frozenset({"LOAD_GLOBAL", "STORE_GLOBAL", "DELETE_GLOBAL", "LOAD_NAME"})
_OWN = __name__.split(".")[0]  # freehorizon: walked like the user's code, wherever it is installed
# Class attributes that describe a class rather than define what it computes (or that a dataclass
# generates from its fields, which are hashed with the instance).
CLASS_METADATA = frozenset({
    "__module__", "__qualname__", "__doc__", "__dict__", "__weakref__", "__annotations__", "__slots__",
    "__dataclass_fields__", "__dataclass_params__", "__match_args__", "__orig_bases__", "__parameters__",
    "__abstractmethods__", "_abc_impl", "__firstlineno__", "__static_attributes__"})
DATACLASS_GENERATED = frozenset({"__init__", "__repr__", "__eq__", "__hash__", "__setattr__", "__delattr__"})
# Class attributes that give access to an instance's data (slots, named-tuple fields), hashed with the instance.
ACCESSORS = (types.MemberDescriptorType, types.GetSetDescriptorType,
              type(collections.namedtuple("_Pair", "a").a))


@functools.lru_cache(maxsize=None)
def is_library(module_name: str | None) -> bool:
    """Whether a module is installed library code (the standard library, site-packages)."""
    if not module_name:
        return False
    top = module_name.split(".")[0]
    if top == _OWN:
        return False
    if top in sys.builtin_module_names or top in getattr(sys, "stdlib_module_names", ()):
        return True
    module = sys.modules.get(top)
    path = getattr(module, "__file__", None)
    if path is None:
        return False
    return os.path.realpath(path).startswith(_LIBRARY_ROOTS)


@functools.lru_cache(maxsize=None)
def library_version(module_name: str) -> str:
    top = module_name.split(".")[0]
    version = getattr(sys.modules.get(top), "__version__", None)
    if version is None:
        try:
            version = importlib.metadata.version(top)
        except importlib.metadata.PackageNotFoundError:
            version = sys.version if top in getattr(sys, "stdlib_module_names", ()) else ""
    return str(version)


def qualname(obj) -> str:
    return f"{getattr(obj, '__module__', None)}.{getattr(obj, '__qualname__', getattr(obj, '__name__', '?'))}"


def walks_class(klass: type) -> bool:
    """Whether a class is the user's code (not a library's, not freehorizon's): its body is hashed."""
    module = getattr(klass, "__module__", None)
    return not is_library(module) and (module or "").split(".")[0] != _OWN


@functools.lru_cache(maxsize=4096)
def global_names(code: types.CodeType) -> frozenset[str]:
    """The names ``code`` (and the code nested in it) loads, stores or deletes as globals."""
    names = {ins.argval for ins in dis.get_instructions(code) if ins.opname in _GLOBAL_OPS}
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= global_names(const)
    return frozenset(names)


@functools.lru_cache(maxsize=4096)
def read_names(code: types.CodeType) -> frozenset[str]:
    """Every name ``code`` (and the code nested in it) reads: globals and attributes (``co_names``)."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= read_names(const)
    return frozenset(names)


def is_jax_array(obj) -> bool:
    jax = sys.modules.get("jax")
    return jax is not None and isinstance(obj, jax.Array)


def is_mj_model(obj) -> bool:
    mujoco = sys.modules.get("mujoco")
    return mujoco is not None and isinstance(obj, mujoco.MjModel)
