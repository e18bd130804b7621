"""The plain numpy twin of a kernel module: the same source executed by the interpreter, numba switched off.

Tests compare a compiled kernel against its twin (numba's typing and its semantics of integer and array
operations against CPython/numpy's); benchmarks time them side by side.
"""

from __future__ import annotations

import importlib.util
from types import ModuleType

import numba


def interpreted(module_name: str) -> ModuleType:
    """A fresh copy of ``module_name`` whose ``@njit`` functions stay plain Python, calls between them and
    into the other kernel modules it imports too."""
    spec = importlib.util.find_spec(module_name)
    if spec is None or spec.loader is None:
        raise ImportError(f"no module {module_name}")
    twin = importlib.util.module_from_spec(spec)
    # numba.config sets its options from the environment at import, out of the type checker's sight
    was = numba.config.DISABLE_JIT  # type: ignore[attr-defined]
    numba.config.DISABLE_JIT = True  # type: ignore[attr-defined]
    try:
        spec.loader.exec_module(twin)
    finally:
        numba.config.DISABLE_JIT = was  # type: ignore[attr-defined]
    for name, value in vars(twin).items():
        if isinstance(value, ModuleType) and value.__name__.endswith("_kernels"):
            setattr(twin, name, interpreted(value.__name__))
    return twin
