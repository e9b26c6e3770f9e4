"""pwactl: explicit minimum-time controllers for piecewise-affine systems.

Library entry points (the CLI is a thin layer over these):

- :func:`load_spec` — read and compile a TOML spec into a :class:`~pwactl.model.Problem`.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("pwactl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"


def load_spec(path):
    """Read, validate and compile the spec at ``path``; see :mod:`pwactl.spec`."""
    from pwactl.spec import load_spec as _load

    return _load(path)


__all__ = ["__version__", "load_spec"]
