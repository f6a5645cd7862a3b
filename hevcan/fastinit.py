"""``fast_init``: a faster ``__init__`` for frozen dataclasses built every cycle.

A frozen dataclass's generated ``__init__`` sets each field with ``object.__setattr__`` — one
Python-level call per field, ≈ 0.7 µs per field here. Snapshots such as the TCU's 27-field
inputs are built every 10 ms on the hot path, so :func:`fast_init` generates an ``__init__``
with the same signature, defaults and default factories that fills the instance ``__dict__``
in one call instead (the trick the plant uses for its truth snapshot). Equality, hashing,
``repr``, ``dataclasses.replace`` and copying are the dataclass's own and unchanged.
Not for classes with ``__post_init__``, ``InitVar``/``init=False`` fields, ``kw_only`` or slots.
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar

T = TypeVar("T")

_NO_ARG = object()


def fast_init(cls: type[T]) -> type[T]:
    """Class decorator (apply it over ``@dataclass(frozen=True)``): see the module docstring."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__slots__") or hasattr(cls, "__post_init__"):
        raise TypeError(f"fast_init needs a plain frozen dataclass without __post_init__, got {cls!r}")
    fields = dataclasses.fields(cls)
    if any(not f.init or f.kw_only for f in fields):
        raise TypeError(f"fast_init: {cls.__name__} has init=False or kw_only fields")
    ns: dict[str, object] = {"_NO_ARG": _NO_ARG}
    params: list[str] = []
    pre: list[str] = []
    for i, f in enumerate(fields):
        if f.default is not dataclasses.MISSING:
            ns[f"_d{i}"] = f.default
            params.append(f"{f.name}=_d{i}")
        elif f.default_factory is not dataclasses.MISSING:
            ns[f"_f{i}"] = f.default_factory
            params.append(f"{f.name}=_NO_ARG")
            pre += [f"    if {f.name} is _NO_ARG:", f"        {f.name} = _f{i}()"]
        else:
            params.append(f.name)
    body = ", ".join(f"{f.name!r}: {f.name}" for f in fields)
    src = "\n".join([f"def __init__(self, {', '.join(params)}):", *pre, f"    self.__dict__.update({{{body}}})"])
    exec(compile(src, f"<fast_init {cls.__qualname__}>", "exec"), ns)  # noqa: S102 - generated from the fields
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"  # type: ignore[attr-defined]
    init.__doc__ = cls.__init__.__doc__
    setattr(cls, "__init__", init)  # noqa: B010 - replacing the method of an existing class
    return cls
