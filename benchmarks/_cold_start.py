"""Shared by the benchmarks: how long the first call of numba code takes in a new process."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile


def first_call(code: str) -> tuple[float, float]:
    """Seconds ``code`` prints (it times its own first call) in two new processes sharing an empty numba
    cache: the first compiles, the second loads what the first cached."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = [float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                     check=True).stdout) for _ in range(2)]
    return runs[0], runs[1]
