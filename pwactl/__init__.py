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


def synthesize(problem, **kw):
    """Minimum-time layers of every phase of ``problem``; see :func:`pwactl.reach.synthesize`."""
    from pwactl.reach import synthesize as _synthesize

    return _synthesize(problem, **kw)


def verify(path, **kw):
    """Verify the result file at ``path``; returns a report; see :func:`pwactl.verify.verify`."""
    from pwactl.verify import verify as _verify

    return _verify(path, **kw)


def load(path):
    """Open the result file at ``path``; returns a :class:`~pwactl.controller.Controller`."""
    from pwactl.controller import load as _load

    return _load(path)


def simulate(path_or_controller, **kw):
    """Closed loop of a stored controller on the continuous-time plant; returns a
    :class:`~pwactl.sim.SimulationResult`; see :func:`pwactl.sim.simulate`."""
    from pwactl.sim import simulate as _simulate

    return _simulate(path_or_controller, **kw)


__all__ = ["__version__", "load_spec", "load", "verify", "synthesize", "simulate"]
