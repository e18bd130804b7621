"""numba's on-disk kernel cache, made aware of kernels that call kernels in other files.

numba checks a cached kernel against its own source file only: a kernel in ``_kf_kernels`` that calls
``_ins_kernels.propagate`` keeps the old compiled INS after ``_ins_kernels.py`` changed (seen here: the KF
ran a stale mechanization until its cache was removed). ``refresh(namespace, *modules)`` at the end of a
kernel module drops its kernels' cache indexes that are older than any of the kernel modules they call,
so they compile afresh once.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import ModuleType


def refresh(namespace: Mapping[str, object], *modules: ModuleType) -> None:
    """Flush the cache of every kernel in ``namespace`` whose index predates a change to ``modules``."""
    changed = max(os.stat(_source(m)).st_mtime for m in modules)
    for obj in namespace.values():
        cache = getattr(obj, "_cache", None)
        if cache is None:  # not a kernel, or a kernel compiled without cache=True
            continue
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if index is not None and os.path.exists(index) and os.stat(index).st_mtime < changed:
            cache.flush()


def _source(module: ModuleType) -> str:
    """The file a kernel module was loaded from (kernel modules are always plain source files)."""
    assert module.__file__ is not None, f"{module.__name__} has no source file"
    return module.__file__
