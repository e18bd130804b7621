"""Building frozen frames on a decoder's hot path.

A frozen slotted dataclass's generated ``__init__`` sets each field through ``object.__setattr__``
(2.5-5 us for the 21 fields of a ``GpsFrame``, as much as all the rest of a #20 decode). Calling the
slots' own descriptors gives the same object in about half that. The builder is generated from the
dataclass's fields the way ``dataclasses`` generates ``__init__`` (same parameters, same defaults), so
it follows any change to the frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")
_FACTORY = object()  # default of a field with a default_factory: call the factory


def builder(cls: type[T]) -> Callable[..., T]:
    """A function with the signature of the slotted dataclass ``cls``'s ``__init__`` that returns the
    instance ``cls(...)`` would."""
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls, "_FACTORY": _FACTORY}
    params, body = [], ["    o = _new(_cls)"]
    for k, f in enumerate(dataclasses.fields(cls)):
        env[f"_set{k}"] = getattr(cls, f.name).__set__
        if f.default is not dataclasses.MISSING:
            env[f"_default{k}"] = f.default
            params.append(f"{f.name}=_default{k}")
        elif f.default_factory is not dataclasses.MISSING:
            env[f"_factory{k}"] = f.default_factory
            params.append(f"{f.name}=_FACTORY")
            body.append(f"    if {f.name} is _FACTORY: {f.name} = _factory{k}()")
        else:
            params.append(f.name)
        body.append(f"    _set{k}(o, {f.name})")
    exec("\n".join([f"def build({', '.join(params)}):", *body, "    return o"]), env)
    return env["build"]
