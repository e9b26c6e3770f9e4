"""The solver's compiled functions: the ahead-of-time build when it is current, else numba's JIT.

The functions are written once, as numba functions, in :mod:`~pwactl.mpqp.certified_lps`
and :mod:`~pwactl.mpqp.region_geometry`.  Loading them through numba's JIT costs about
0.4 s in every fresh process (numba's start plus one cache load per function), more than
a small mp-QP takes; so :mod:`~pwactl.mpqp.aot_build` compiles the same functions into
one extension module, which imports in about a millisecond and without numba.  Its file
name carries a hash of the sources it was built from, so an edit to them makes it stale
and the JIT is used until it is rebuilt (``python -m pwactl.mpqp.aot_build``).  Both give
the same floating-point results (no fast-math, no fused multiply-add; checked on the
problems of ``bench/mpqp.py`` by ``tests/test_mpqp_aot.py``).

``PWACTL_MPQP_KERNELS=jit`` forces the JIT, ``=aot`` makes a missing build an error.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import sys
from types import SimpleNamespace

import numpy as np

from pwactl.geometry.tolerances import (FEAS_TOL, LICQ_TOL, MPQP_KERNEL_DUAL_TOL, MPQP_KERNEL_MARGIN,
                                        MPQP_KERNEL_REDUNDANT_MARGIN, RAY_PARALLEL_TOL)

# defined before the functions are bound: the JIT modules import them from here
KERNEL_OPTIMAL = 0     #: optimal, certificate checked
KERNEL_UNDECIDED = 1   #: no certificate: ask the status-checked DAQP/HiGHS path

#: the tolerances handed to every LP kernel: FEAS_TOL, MPQP_KERNEL_DUAL_TOL, MPQP_KERNEL_MARGIN,
#: LICQ_TOL (working rows independent), RAY_PARALLEL_TOL (a row blocks a step direction d
#: when ``a d > RAY_PARALLEL_TOL |d|``) and MPQP_KERNEL_REDUNDANT_MARGIN
TOLS = np.array([FEAS_TOL, MPQP_KERNEL_DUAL_TOL, MPQP_KERNEL_MARGIN, LICQ_TOL, RAY_PARALLEL_TOL,
                 MPQP_KERNEL_REDUNDANT_MARGIN])

#: the compiled functions the solver calls (the other numba functions are their callees)
FUNCTIONS = ("box_sides", "chebyshev_ball", "facet_chebyshev_lp", "facet_cuts", "facet_frame",
             "point_accepted", "redundancy_pass", "active_set_law_kernel", "chebyshev_lp",
             "coincidence", "facets_to_skip", "first_containing", "law_matches", "licq_bracket",
             "polygon_facets", "probe_step", "qp_point_feasible", "ray_facets", "ray_hit",
             "region_rows", "touch", "violates")

__all__ = ["KERNEL_OPTIMAL", "KERNEL_UNDECIDED", "TOLS", "FUNCTIONS", "KERNELS",
           "aot_module_name", "aot_search_dirs", *FUNCTIONS]

_HERE = os.path.dirname(os.path.abspath(__file__))
#: the files whose content decides the compiled code (the signatures are in aot_build.py)
_SOURCES = ("certified_lps.py", "region_geometry.py", "aot_build.py")


def aot_module_name() -> str:
    """Name of the extension module built from the current sources (and numpy's major version)."""
    h = hashlib.sha256(np.__version__.split(".")[0].encode())
    for name in _SOURCES:
        with open(os.path.join(_HERE, name), "rb") as fh:
            h.update(fh.read())
    return "mpqp_kernels_" + h.hexdigest()[:16]


def aot_search_dirs() -> tuple:
    """Where a build is looked for: the package (a wheel's) and its ``__pycache__`` (a
    source tree's, like numba's cache)."""
    return (_HERE, os.path.join(_HERE, "__pycache__"))


def _load_aot():
    """The current build as a module, or ``(None, why not)``."""
    name = aot_module_name()
    for d in aot_search_dirs():
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = os.path.join(d, name + suffix)
            if os.path.exists(path):
                spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(spec)
                try:
                    spec.loader.exec_module(module)
                except ImportError as exc:        # e.g. built against a newer numpy
                    return None, f"{path} does not load ({exc})"
                return module, ""
    return None, f"no {name} in {' or '.join(aot_search_dirs())}"


def _load():
    mode = os.environ.get("PWACTL_MPQP_KERNELS", "auto")
    if mode not in ("auto", "aot", "jit"):
        raise ValueError(f"PWACTL_MPQP_KERNELS={mode!r}: expected auto, aot or jit")
    if mode != "jit":
        module, why = _load_aot()
        if module is not None:
            return module, "aot"
        if mode == "aot":
            raise ImportError(f"PWACTL_MPQP_KERNELS=aot but {why}; build it with "
                              f"`{sys.executable} -m pwactl.mpqp.aot_build`")
    from . import certified_lps, region_geometry

    return SimpleNamespace(**{n: getattr(certified_lps if n in certified_lps.__all__
                                         else region_geometry, n) for n in FUNCTIONS}), "jit"


_impl, KERNELS = _load()   #: KERNELS: "aot" or "jit", which build the functions below come from

# the small LPs with a checked certificate (certified_lps)
box_sides = _impl.box_sides
chebyshev_ball = _impl.chebyshev_ball
facet_chebyshev_lp = _impl.facet_chebyshev_lp
facet_cuts = _impl.facet_cuts
facet_frame = _impl.facet_frame
point_accepted = _impl.point_accepted
redundancy_pass = _impl.redundancy_pass
# the region arithmetic that needs no LP (region_geometry)
active_set_law_kernel = _impl.active_set_law_kernel
chebyshev_lp = _impl.chebyshev_lp
coincidence = _impl.coincidence
facets_to_skip = _impl.facets_to_skip
first_containing = _impl.first_containing
law_matches = _impl.law_matches
licq_bracket = _impl.licq_bracket
polygon_facets = _impl.polygon_facets
probe_step = _impl.probe_step
qp_point_feasible = _impl.qp_point_feasible
ray_facets = _impl.ray_facets
ray_hit = _impl.ray_hit
region_rows = _impl.region_rows
touch = _impl.touch
violates = _impl.violates
