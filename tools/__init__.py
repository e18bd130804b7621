"""The ``navhil`` command line and everything that touches files."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("navhil")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+source"
