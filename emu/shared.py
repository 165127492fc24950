"""Instrumented shared state: the data port code shares between tasks, declared so races show.

Three ways to declare it, all reporting each load and store to the kernel
(``Kernel.access``: a scheduling point, seen by the detectors with task, core, time, call site
and the locks held)::

    counter = Shared("counter", 0)          # a cell: counter.get(), counter.set(v)

    class MotionService:                    # a field: port code reads like the C++
        longitudinal = shared_field(0.0)
        def set_command(self, x): self.longitudinal = x

    pose = SharedStruct("pose", x_mm=0.0, y_mm=0.0, yaw=0.0)   # fields accessed one by one,
    pose.x_mm = 1.0; a = pose.snapshot()                        # so a read can be torn

Outside a kernel run (test setup, host code) accesses are plain and unreported. An access from
an ISR is reported with the core's ISR pseudo-task as its actor.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from typing import Any, Generic, TypeVar

from emu import kernel as _kernel_mod
from emu.kernel import _short

T = TypeVar("T")

__all__ = ["Shared", "SharedStruct", "shared_field", "site_of"]


_FILES: dict[Any, str] = {}  # code object -> short file name


def _site(f: Any) -> str:
    """``file:line`` of frame ``f`` (file names shortened once per code object)."""
    code = f.f_code
    name = _FILES.get(code)
    if name is None:
        name = _FILES[code] = _short(code.co_filename)
    return f"{name}:{f.f_lineno}"


def site_of(depth: int) -> str:
    """``file:line`` of the frame ``depth`` levels above the caller (the port's call site)."""
    return _site(sys._getframe(depth + 1))


def _caller_site_if_watched() -> str:
    """The site two frames up when a monitor watches accesses, else "" (no frame walk)."""
    k = _kernel_mod._current
    return _site(sys._getframe(2)) if k is not None and k._h.access else ""


class Shared(Generic[T]):
    """One instrumented shared variable: ``get()`` is a load, ``set(v)`` a store."""

    __slots__ = ("name", "_value", "__weakref__")

    def __init__(self, name: str, value: T) -> None:
        self.name = name
        self._value = value

    def get(self) -> T:
        """Load the value (a scheduling point, reported as a read at the caller's line)."""
        k = _kernel_mod._current
        if k is not None:
            k.access(self, False, _site(sys._getframe(1)) if k._h.access else "")
        return self._value

    def set(self, value: T) -> None:
        """Store ``value`` (a scheduling point, reported as a write at the caller's line)."""
        k = _kernel_mod._current
        if k is not None:
            k.access(self, True, _site(sys._getframe(1)) if k._h.access else "")
        self._value = value

    def peek(self) -> T:
        """The value without reporting an access (for assertions after a run)."""
        return self._value

    def poke(self, value: T) -> None:
        """Store without reporting an access (for test setup)."""
        self._value = value

    def _load(self, site: str) -> T:
        k = _kernel_mod._current
        if k is not None:
            k.access(self, False, site)
        return self._value

    def _store(self, value: T, site: str) -> None:
        k = _kernel_mod._current
        if k is not None:
            k.access(self, True, site)
        self._value = value

    def __repr__(self) -> str:
        return f"Shared({self.name!r}, {self._value!r})"


class shared_field(property, Generic[T]):  # noqa: N801 - reads like a declaration, as dataclasses.field
    """A class-level declaration making an attribute a :class:`Shared` cell per instance.

    ``obj.attr`` loads and ``obj.attr = v`` stores through the instance's cell (created on first
    use with ``default``), named ``ClassName.attr``. The class must have a ``__dict__``. (A
    property, so the attribute access reaches the load and store functions without a Python
    ``__get__``/``__set__`` dispatch.)
    """

    def __init__(self, default: T | None = None, *, name: str | None = None) -> None:
        super().__init__()
        self.default = default
        self.name = name
        self.attr = ""

    def __set_name__(self, owner: type, name: str) -> None:
        attr = self.attr = "_shared_" + name
        if self.name is None:
            self.name = f"{owner.__name__}.{name}"
        cell = self.cell

        def load(obj: Any) -> Any:
            c = getattr(obj, attr, None) or cell(obj)  # (a Shared is always true)
            k = _kernel_mod._current
            if k is not None:
                k.access(c, False, _site(sys._getframe(1)) if k._h.access else "")
            return c._value

        def store(obj: Any, value: Any) -> None:
            c = getattr(obj, attr, None) or cell(obj)  # (a Shared is always true)
            k = _kernel_mod._current
            if k is not None:
                k.access(c, True, _site(sys._getframe(1)) if k._h.access else "")
            c._value = value

        super().__init__(load, store, None, self.__doc__)

    def cell(self, obj: Any) -> Shared[T]:
        """The instance's cell (created with the default on first use)."""
        # getattr/setattr, not obj.__dict__: touching __dict__ turns the instance's inline
        # attribute values into a dict, which makes every attribute and method access on it
        # slower for good (CPython 3.11+)
        c = getattr(obj, self.attr, None)
        if c is None:
            c = Shared(str(self.name), self.default)
            setattr(obj, self.attr, c)
        return c


class SharedStruct:
    """A struct of shared fields, each its own cell (``name.field``), loaded and stored one by one.

    ``s.x = 1`` and ``s.x`` are single-field accesses; :meth:`snapshot` reads every field in
    declaration order and :meth:`update` writes the given ones in order, each an access and a
    scheduling point, exactly as C copies a struct member by member (so a reader can see a torn
    mix of old and new fields).
    """

    __slots__ = ("_name", "_cells")

    def __new__(cls, *args: Any, **fields: Any) -> SharedStruct:
        """An instance of a subclass with a field descriptor per field name (no __getattr__)."""
        if cls in _GENERATED:  # copy/pickle reconstruct: already the generated class
            return object.__new__(cls)
        return object.__new__(_struct_class(cls, tuple(fields)))

    def __init__(self, name: str, **fields: Any) -> None:
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_cells",
                           {f: Shared(f"{name}.{f}", v) for f, v in fields.items()})

    def __getattr__(self, field: str) -> Any:  # fields without a descriptor (_field_load)
        try:
            c = self._cells[field]
        except KeyError:
            raise AttributeError(f"struct {self._name!r} has no field {field!r}") from None
        k = _kernel_mod._current
        if k is not None:
            k.access(c, False, _site(sys._getframe(1)) if k._h.access else "")
        return c._value

    def __setattr__(self, field: str, value: Any) -> None:
        try:
            c = self._cells[field]
        except KeyError:
            raise AttributeError(f"struct {self._name!r} has no field {field!r}") from None
        k = _kernel_mod._current
        if k is not None:
            k.access(c, True, _site(sys._getframe(1)) if k._h.access else "")
        c._value = value

    def snapshot(self) -> dict[str, Any]:
        """Read every field in order (one access each, attributed to the caller's line)."""
        site = _caller_site_if_watched()
        out = {}
        for f, c in self._cells.items():
            out[f] = c._load(site)
        return out

    def update(self, **values: Any) -> None:
        """Write the given fields in declaration order (one access each, at the caller's line)."""
        site = _caller_site_if_watched()
        for f, c in self._cells.items():
            if f in values:
                c._store(values[f], site)

    def cell(self, field: str) -> Shared[Any]:
        """The cell of one field (for detectors and assertions)."""
        return self._cells[field]

    def peek(self) -> dict[str, Any]:
        """Every field's value without reporting accesses."""
        return {f: c._value for f, c in self._cells.items()}

    def __iter__(self) -> Iterator[str]:
        return iter(self._cells)

    def __repr__(self) -> str:
        return f"SharedStruct({self._name!r}, {self.peek()!r})"


def _field_load(field: str) -> property:
    """A struct field's load, found by the class lookup (``__getattr__`` costs an exception)."""

    def load(obj: Any) -> Any:
        c = obj._cells[field]
        k = _kernel_mod._current
        if k is not None:
            k.access(c, False, _site(sys._getframe(1)) if k._h.access else "")
        return c._value

    return property(load, None, None, f"struct field {field!r} (a load; stores: __setattr__)")


_STRUCT_CLASSES: dict[tuple[type, tuple[str, ...]], type] = {}
_GENERATED: set[type] = set()


def _struct_class(base: type, fields: tuple[str, ...]) -> type:
    """The subclass of ``base`` (named as it) with a load descriptor per field (cached)."""
    cls = _STRUCT_CLASSES.get((base, fields))
    if cls is None:
        ns: dict[str, Any] = {"__slots__": (), "__module__": base.__module__,
                              "__qualname__": base.__qualname__}
        for f in fields:
            if not hasattr(base, f):  # a field named like a method stays behind the method
                ns[f] = _field_load(f)
        cls = _STRUCT_CLASSES[(base, fields)] = type(base.__name__, (base,), ns)
        _GENERATED.add(cls)
    return cls
