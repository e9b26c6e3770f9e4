"""The installed pwactl version (the run directory and the result file record it)."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("pwactl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"
