"""pwactl: explicit minimum-time controllers for piecewise-affine systems.

The library calls the command line is a thin layer over (each imported on first use):

- :func:`load_spec` — read and compile a TOML spec into a :class:`~pwactl.model.Problem`;
- :func:`synthesize` — the minimum-time layers of every phase;
- :func:`build` — what ``pwactl synth`` does: synthesis, law, result file
  (:func:`resume_build`: what ``pwactl resume`` does);
- :func:`load` — a stored controller, whose ``evaluate(X)`` is the law at states;
- :func:`verify`, :func:`simulate`, :func:`export` — prove, simulate, export as C.
"""

from importlib import import_module

from pwactl.version import __version__

#: public name -> (module, attribute)
_WHERE = {"load_spec": ("pwactl.spec", "load_spec"),
          "synthesize": ("pwactl.reach.synthesis", "synthesize"),
          "build": ("pwactl.main_job", "build"),
          "resume_build": ("pwactl.main_job", "resume_build"),
          "load": ("pwactl.controller", "load"),
          "verify": ("pwactl.verify", "verify"),
          "simulate": ("pwactl.sim", "simulate"),
          "export": ("pwactl.export", "export_c")}

__all__ = ["__version__", *_WHERE]


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, attr = _WHERE[name]
    value = getattr(import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *__all__])
