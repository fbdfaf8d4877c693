"""fingerprint(obj): a sha256 of everything that defines a system, the same in every process.

A checkpointed sweep (:mod:`freehorizon.horizon.checkpoint`) keys its stored rows on
``fingerprint(system)``: two systems with the same fingerprint define the same FH-OCP at every
horizon, so a stored row of one is a row of the other. The fingerprint is a stream of tagged,
length-prefixed tokens into one sha256, walking the object recursively:

    None, bool, int, float, complex, str, bytes   their value (floats by ``float.hex``)
    enum members                                  the enum's qualified name and the member's name
    NumPy / JAX arrays and NumPy scalars          dtype, shape and the C-ordered bytes
    tuple, list, dict (and subclasses)            the type's name and the items, in order
    set, frozenset                                the items' digests, sorted
    dataclass instances                           the type's qualified name and every field
    Python functions                              the code object (bytecode, constants with the
                                                  nested code objects, names, argument counts),
                                                  defaults, closure cells' contents, and the
                                                  module globals the code loads by name
    modules (a global or a cell)                  the name, and each module attribute whose name
                                                  the code reads (``params.L``, ``params.helper``)
    functools.partial, bound methods              the function, its arguments / its ``__self__``
    mujoco.MjModel                                the bytes of the model saved as MJB
    JAX pytree nodes                              the node's type, auxiliary data and children
    the user's classes                            the qualified name and, along the MRO, every class
                                                  attribute, method, static/class method, property
    freehorizon's and libraries' classes          their qualified name (and the library's version)
    library functions                             their qualified name and the library's version
    other objects                                 the type's qualified name and ``vars()`` / slots

An instance of a class hashes its class too: the user's class by its whole body (a ``self.L``
class attribute, a helper method its ``__call__`` calls), a freehorizon class by the code of its
``__call__`` (a cost with ``__call__``). Line numbers, file names and function names are left
out: moving a function or renaming it does not change what it computes. Code that lives in an
installed library (site-packages or the standard library: jax, numpy, mujoco) is named, not
walked; its behaviour is pinned by the library's version. freehorizon's own functions are walked
whatever the install mode (``euler(ode, dt, substeps)`` is a closure over the ODE, the step and
the substep count). An attribute reached by a computed name (``getattr(params, name)``) or a
module imported inside a function body is not seen. A cycle is hashed as a reference to the
object on the walk's stack (its depth), never by ``id()``; strings are hashed by value, never
by ``hash()`` (``PYTHONHASHSEED`` differs between processes).

What the walk cannot hash (a SWIG or C object without data it can read, a generator, a lock)
raises :class:`Unfingerprintable`, naming the path to it, e.g.
``problem.dynamics -> closure 'sim' -> <SwigPyObject>``.

"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import struct
import sys
import types

import numpy as np

from freehorizon._fingerprint_names import (
    ACCESSORS, CLASS_METADATA, DATACLASS_GENERATED, global_names, is_jax_array, is_library, is_mj_model,
    library_version, qualname, read_names, walks_class,
)


class Unfingerprintable(ValueError):
    """An object the fingerprint cannot hash; the message names the path to it."""


def fingerprint(obj, *, name: str = "obj") -> str:
    """The sha256 hex digest of ``obj`` and everything it refers to (see the module docstring).

    ``name`` starts the path an :class:`Unfingerprintable` error names (``"system"`` gives
    ``"system.dynamics -> closure 'h'"``).
    """
    walk = _Walk()
    h = hashlib.sha256()
    walk.feed(h, obj, name)
    return h.hexdigest()


class _Walk:
    """One fingerprint's walk: the stack of objects being hashed (for cycles) and array digests."""

    def __init__(self):
        self._stack: list[int] = []  # id() of the objects on the walk's path (never hashed)
        self._digests: dict[int, tuple[object, bytes]] = {}  # id -> (the object, kept alive; its digest)
        self._reads: list[frozenset[str]] = []  # the names the code reading a module reads off it

    # -- tokens
    @staticmethod
    def _put(h, tag: str, data: bytes = b"") -> None:
        h.update(tag.encode() + b"\0" + struct.pack("<Q", len(data)) + data)

    def _text(self, h, tag: str, text: str) -> None:
        self._put(h, tag, text.encode("utf-8", "surrogatepass"))

    # -- the walk
    def feed(self, h, obj, path: str) -> None:
        if obj is None or obj is Ellipsis or obj is NotImplemented:
            self._text(h, "singleton", repr(obj))
            return
        if isinstance(obj, enum.Enum):
            self._text(h, "enum", f"{qualname(type(obj))}.{obj.name}")
            return
        if isinstance(obj, (np.ndarray, np.generic)) or is_jax_array(obj):
            self._array(h, obj, path)
            return
        if isinstance(obj, bool):
            self._text(h, "bool", repr(obj))
            return
        if isinstance(obj, int):
            self._text(h, "int", str(int(obj)))
            return
        if isinstance(obj, float):
            self._text(h, "float", float(obj).hex())
            return
        if isinstance(obj, complex):
            self._text(h, "complex", f"{obj.real.hex()},{obj.imag.hex()}")
            return
        if isinstance(obj, str):
            self._text(h, "str", str(obj))
            return
        if isinstance(obj, (bytes, bytearray, memoryview)):
            self._put(h, "bytes", bytes(obj))
            return
        if isinstance(obj, types.ModuleType) and (not self._reads or is_library(obj.__name__)):
            self._text(h, "module", obj.__name__)
            return
        if isinstance(obj, type) and not walks_class(obj):
            self._named(h, "type", obj)
            return
        if isinstance(obj, types.CodeType):
            self._code(h, obj, path)
            return
        key = id(obj)
        if key in self._stack:  # a cycle: refer to the object on the stack by its depth
            self._text(h, "cycle", str(len(self._stack) - self._stack.index(key)))
            return
        self._stack.append(key)
        try:
            self._compound(h, obj, path)
        finally:
            self._stack.pop()

    def _compound(self, h, obj, path: str) -> None:
        if isinstance(obj, types.ModuleType):  # reached from code that reads attributes off it
            self._module(h, obj, path)
            return
        if isinstance(obj, type):
            self._class(h, obj, path)
            return
        if isinstance(obj, functools.partial):
            self._text(h, "partial", qualname(type(obj)))
            self.feed(h, obj.func, f"{path} -> partial.func")
            self._items(h, obj.args, f"{path} -> partial.args")
            self._mapping(h, dict(sorted(obj.keywords.items())), f"{path} -> partial.keywords")
            return
        if isinstance(obj, types.MethodType):
            self._text(h, "method", "")
            self.feed(h, obj.__func__, f"{path} -> method")
            self.feed(h, obj.__self__, f"{path} -> self")
            return
        if isinstance(obj, types.FunctionType):
            self._function(h, obj, path)
            return
        if isinstance(obj, (tuple, list, dict)):
            if isinstance(obj, dict):
                self._text(h, "dict", qualname(type(obj)))
                self._mapping(h, obj, path)
            else:
                self._text(h, "sequence", qualname(type(obj)))
                self._items(h, obj, path)
            if walks_class(type(obj)):  # the user's NamedTuple or dict subclass: its methods too
                self.feed(h, type(obj), f"{path} -> class")
            return
        if isinstance(obj, (set, frozenset)):
            self._text(h, "set", qualname(type(obj)))
            digests = []
            for item in obj:
                sub = hashlib.sha256()
                self.feed(sub, item, f"{path} -> item")
                digests.append(sub.digest())
            for d in sorted(digests):
                self._put(h, "item", d)
            return
        if is_mj_model(obj):
            self._mj_model(h, obj)
            return
        if dataclasses.is_dataclass(obj):
            self._named(h, "dataclass", type(obj))
            for field in dataclasses.fields(obj):
                self._text(h, "field", field.name)
                self.feed(h, getattr(obj, field.name), f"{path}.{field.name}")
            self._class_code(h, obj, path)
            return
        if isinstance(obj, (types.BuiltinFunctionType, np.ufunc)) or (
                callable(obj) and not hasattr(obj, "__dict__") and is_library(getattr(obj, "__module__", None))
                and hasattr(obj, "__qualname__")):
            self._library_callable(h, obj, path)
            return
        wrapped = getattr(obj, "__wrapped__", None)
        if wrapped is not None and callable(obj) and is_library(type(obj).__module__):  # jax.jit(f) and the like
            if is_library(getattr(obj, "__module__", None)):
                self._library_callable(h, obj, path)
            else:
                self._named(h, "wrapper", type(obj))
                self.feed(h, wrapped, f"{path} -> wrapped")
            return
        if self._pytree(h, obj, path):
            return
        self._object(h, obj, path)

    def _items(self, h, items, path: str) -> None:
        self._text(h, "len", str(len(items)))
        for i, item in enumerate(items):
            self.feed(h, item, f"{path}[{i}]")

    def _mapping(self, h, mapping: dict, path: str) -> None:
        self._text(h, "len", str(len(mapping)))
        for k, v in mapping.items():
            self.feed(h, k, f"{path} -> key")
            self.feed(h, v, f"{path}[{k!r}]")

    def _named(self, h, tag: str, obj) -> None:
        """A class or library object by its qualified name (and a library's version)."""
        module = getattr(obj, "__module__", None)
        version = library_version(module) if is_library(module) else ""
        self._text(h, tag, f"{qualname(obj)}@{version}")

    def _library_callable(self, h, obj, path: str) -> None:
        if not hasattr(obj, "__qualname__") and not hasattr(obj, "__name__"):
            raise Unfingerprintable(f"{path} -> <{type(obj).__name__}>: a library callable without a name")
        self._named(h, "library", obj)

    def _array(self, h, obj, path: str) -> None:
        key = id(obj)
        cached = self._digests.get(key)
        if cached is None:
            try:
                a = np.asarray(obj)
            except Exception as exc:  # noqa: BLE001 - a tracer, a deleted buffer: named in the error
                raise Unfingerprintable(f"{path} -> <{type(obj).__name__}>: its values cannot be read ({exc})") from exc
            sub = hashlib.sha256()
            self._text(sub, "array", f"{a.dtype.str}{a.shape}")
            if a.dtype.hasobject:
                for i, item in enumerate(a.ravel().tolist()):
                    self.feed(sub, item, f"{path}[{i}]")
            else:
                sub.update(np.ascontiguousarray(a).view(np.uint8).data if a.size else b"")
            cached = self._digests[key] = (obj, sub.digest())
        self._put(h, "array", cached[1])

    def _code(self, h, code: types.CodeType, path: str) -> None:
        self._text(h, "code", ",".join(str(getattr(code, a)) for a in (
            "co_argcount", "co_posonlyargcount", "co_kwonlyargcount", "co_flags", "co_nlocals")))
        self._put(h, "co_code", code.co_code)
        self._put(h, "co_exceptiontable", getattr(code, "co_exceptiontable", b""))
        for attr in ("co_names", "co_varnames", "co_freevars", "co_cellvars"):
            self._text(h, attr, "\0".join(getattr(code, attr)))
        self._text(h, "co_consts", str(len(code.co_consts)))
        for const in code.co_consts:
            self.feed(h, const, f"{path} -> constant")

    def _function(self, h, fn: types.FunctionType, path: str) -> None:
        if is_library(fn.__module__):
            self._named(h, "library", fn)
            return
        self._text(h, "function", "")
        self._code(h, fn.__code__, path)
        self.feed(h, fn.__defaults__, f"{path} -> defaults")
        self.feed(h, None if fn.__kwdefaults__ is None else dict(sorted(fn.__kwdefaults__.items())),
                  f"{path} -> keyword defaults")
        reads = read_names(fn.__code__)
        for name, cell in zip(fn.__code__.co_freevars, fn.__closure__ or ()):
            self._text(h, "cell", name)
            try:
                value = cell.cell_contents
            except ValueError:  # an empty cell (a variable not yet assigned)
                self._text(h, "empty", "")
                continue
            self._read(h, value, reads, f"{path} -> closure {name!r}")
        g = fn.__globals__
        for name in sorted(global_names(fn.__code__)):
            if name in g:
                self._text(h, "global", name)
                self._read(h, g[name], reads, f"{path} -> global {name!r}")

    def _read(self, h, value, reads: frozenset[str], path: str) -> None:
        """A value code reads; of a module that is not a library, the attributes the code names."""
        if not isinstance(value, types.ModuleType) or is_library(value.__name__):
            self.feed(h, value, path)
            return
        self._reads.append(reads)
        try:
            self.feed(h, value, path)
        finally:
            self._reads.pop()

    def _module(self, h, module: types.ModuleType, path: str) -> None:
        self._text(h, "module", module.__name__)
        reads, state = self._reads[-1], vars(module)
        for name in sorted(reads & state.keys()):
            self._text(h, "attr", name)
            self.feed(h, state[name], f"{path}.{name}")

    def _class(self, h, klass: type, path: str) -> None:
        """The user's class: its name and, along the MRO, every attribute that defines what it computes."""
        cached = self._digests.get(id(klass))
        if cached is None:
            sub = hashlib.sha256()
            self._named(sub, "class", klass)
            for base in klass.__mro__:
                if not walks_class(base):
                    continue
                skip = CLASS_METADATA | (DATACLASS_GENERATED if dataclasses.is_dataclass(base) else frozenset())
                self._text(sub, "base", "")
                for name, value in sorted(vars(base).items()):
                    if name in skip or isinstance(value, ACCESSORS):
                        continue
                    if isinstance(value, (staticmethod, classmethod)):
                        value = value.__func__
                    elif isinstance(value, property):
                        value = (value.fget, value.fset, value.fdel)
                    elif isinstance(value, functools.cached_property):  # not its lock
                        value = value.func
                    self._text(sub, "attr", name)
                    self.feed(sub, value, f"{path}.{name}")
            cached = self._digests[id(klass)] = (klass, sub.digest())
        self._put(h, "class", cached[1])

    def _class_code(self, h, obj, path: str) -> None:
        """What ``type(obj)`` computes: the user's class whole, else the code of a non-library ``__call__``."""
        klass = type(obj)
        if walks_class(klass):
            self.feed(h, klass, f"{path} -> class")
            return
        call = getattr(klass, "__call__", None)
        if isinstance(call, types.FunctionType) and not is_library(call.__module__):
            self._text(h, "__call__", "")
            self._function(h, call, f"{path} -> __call__")

    def _mj_model(self, h, model) -> None:
        import mujoco  # only reached for a mujoco object, so mujoco is imported

        key = id(model)
        cached = self._digests.get(key)
        if cached is None:
            buffer = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
            mujoco.mj_saveModel(model, None, buffer)
            cached = self._digests[key] = (model, hashlib.sha256(buffer.data).digest())
        self._text(h, "mjmodel", library_version("mujoco"))
        self._put(h, "mjb", cached[1])

    def _pytree(self, h, obj, path: str) -> bool:
        """A registered JAX pytree node (a custom class): its type, aux data and children."""
        jax = sys.modules.get("jax")
        if jax is None:
            return False
        children, treedef = jax.tree_util.tree_flatten(obj, is_leaf=lambda x: x is not obj)
        if treedef.num_leaves == 1 and treedef.num_nodes == 1 and len(children) == 1 and children[0] is obj:
            return False  # a leaf: not a pytree node
        node_type, aux = treedef.node_data()
        self._named(h, "pytree", node_type)
        self.feed(h, aux, f"{path} -> pytree aux")
        self._items(h, children, path)
        self._class_code(h, obj, path)
        return True

    def _object(self, h, obj, path: str) -> None:
        state = getattr(obj, "__dict__", None)
        slots = [s for klass in type(obj).__mro__ for s in getattr(klass, "__slots__", ())
                 if s not in ("__dict__", "__weakref__")]
        if not isinstance(state, dict) and not slots:
            raise Unfingerprintable(
                f"{path} -> <{type(obj).__name__}>: an object of type {qualname(type(obj))} has no data the "
                "fingerprint can read (no fields, no __dict__, no slots)")
        self._named(h, "object", type(obj))
        if isinstance(state, dict):
            for k, v in state.items():
                self._text(h, "attr", str(k))
                self.feed(h, v, f"{path}.{k}")
        for s in slots:
            if hasattr(obj, s):
                self._text(h, "slot", s)
                self.feed(h, getattr(obj, s), f"{path}.{s}")
        self._class_code(h, obj, path)
