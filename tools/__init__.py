"""The ``navhil`` command line and everything that touches files."""

import os
from importlib.metadata import PackageNotFoundError, version

# One BLAS thread, set before numpy loads: the fusion's small solves gain nothing from more, and BLAS
# threads spinning on the rig's shared cores made a 0.4 ms LSSVM fit take up to 355 ms
# (benchmarks/lssvm_speed.py). A user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

try:
    __version__ = version("navhil")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+source"
