"""Ahead-of-time build of the solver's compiled functions: ``python -m pwactl.mpqp.aot_build [DIR]``.

numba's ``pycc`` compiles the numba functions of :mod:`~pwactl.mpqp.certified_lps` and
:mod:`~pwactl.mpqp.region_geometry` (the names of :data:`~pwactl.mpqp.compiled.FUNCTIONS`)
into one extension module that needs numpy but not numba at run time; it is named by
:func:`~pwactl.mpqp.compiled.aot_module_name` and written to ``DIR`` (default: the package's
``__pycache__``, where :mod:`~pwactl.mpqp.compiled` looks for it).  Arrays are declared of
any layout (``A``), so a strided argument is read correctly; the code is built for the
generic CPU of the architecture, so it runs wherever the wheel does.  A build takes about
a minute on one core.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

__all__ = ["SIGNATURES", "build"]

#: argument types of every exported function, in numba's notation (arrays of any layout);
#: the return types are inferred.  ``M``: 2-D float64, ``V``: 1-D float64, ``I``: 1-D int64,
#: ``B``: 1-D bool, ``f``/``i``/``b``: float64/int64/bool scalars.
SIGNATURES = {
    "box_sides": "M V V V",
    "chebyshev_ball": "M V f V",
    "facet_chebyshev_lp": "M V i f f",
    "facet_cuts": "M V i i M V f V f f V",
    "facet_frame": "M V V f f",
    "point_accepted": "M V V f f",
    "redundancy_pass": "M V B I i V f f V",
    "active_set_law_kernel": "M M M V V M M V I",
    "chebyshev_lp": "M V f",
    "coincidence": "M V I V V f f",
    "facets_to_skip": "M V I I B M V M I f f i",
    "first_containing": "M V I i V f",
    "law_matches": "M V M V V V f",
    "licq_bracket": "M I f",
    "polygon_facets": "M V I f f f",
    "probe_step": "V V f M V M V I i f",
    "qp_point_feasible": "M V V f",
    "ray_facets": "M V V f",
    "ray_hit": "M V V i",
    "region_rows": "I M V M V M V V V M f V V b f",
    "touch": "M V V V f f f",
    "violates": "M V V f",
}


def _types():
    from numba import types as nt

    return {"M": nt.float64[:, :], "V": nt.float64[:], "I": nt.int64[:], "B": nt.boolean[:],
            "f": nt.float64, "i": nt.int64, "b": nt.boolean}


def _signature(function, args):
    """``return_type(*args)`` of a numba function, the return type from numba's type inference."""
    from numba.core import compiler, registry
    from numba.core.typed_passes import type_inference_stage

    typing, target = registry.cpu_target.typing_context, registry.cpu_target.target_context
    typing.refresh()
    target.refresh()
    inferred = type_inference_stage(typing, target, compiler.run_frontend(function), args, None)
    return inferred.return_type(*args)


def build(directory=None, verbose=False) -> str:
    """Compile the extension module into ``directory`` and return its path.

    Written under a temporary name and renamed, so a process loading it never sees half a
    file; builds of other sources in ``directory`` are removed.
    """
    import warnings

    from numba.core.errors import NumbaPendingDeprecationWarning

    with warnings.catch_warnings():            # pycc is "pending deprecation" since numba 0.57
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        from numba.pycc import CC

    from . import certified_lps, compiled, region_geometry

    if set(SIGNATURES) != set(compiled.FUNCTIONS):
        raise RuntimeError("aot_build.SIGNATURES and compiled.FUNCTIONS name different functions")
    directory = os.path.abspath(directory or compiled.aot_search_dirs()[-1])
    os.makedirs(directory, exist_ok=True)
    name = compiled.aot_module_name()
    types = _types()
    cc = CC(name)
    cc.verbose = verbose
    for fn in compiled.FUNCTIONS:
        module = certified_lps if fn in certified_lps.__all__ else region_geometry
        py_func = getattr(module, fn).py_func
        cc.export(fn, _signature(py_func, tuple(types[t] for t in SIGNATURES[fn].split())))(py_func)
    tmp = tempfile.mkdtemp(prefix=".aot-", dir=directory)
    try:
        cc.output_dir = tmp
        cc.compile()
        target = os.path.join(directory, cc.output_file)
        os.replace(os.path.join(tmp, cc.output_file), target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for other in os.listdir(directory):
        if other.startswith("mpqp_kernels_") and not other.startswith(name):
            os.unlink(os.path.join(directory, other))
    return target


if __name__ == "__main__":
    _dirs = [a for a in sys.argv[1:] if a != "-v"]
    print(build(_dirs[0] if _dirs else None, verbose="-v" in sys.argv))
