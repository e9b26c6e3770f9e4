"""What the local workers' forkserver imports before it forks them (its first preload).

The synthesis' tasks and the parts of scipy they import lazily (qhull in the
pre-sets, ``nnls`` in the inner approximations; threadpoolctl, which every
worker uses first): a worker forked without them paid about 0.6 s of imports
on its first tasks, every worker again; the forkserver pays it once, while
the main process runs the first batches itself.

BLAS gets one thread, before numpy is loaded: the workers run single-threaded
BLAS anyway (:func:`~pwactl.reach.local_workers.single_threaded_blas`), and
each OpenBLAS pool thread (numpy's and scipy's each have one per further
core) spins for about 0.1 s when its library loads and after calls; in the
forkserver the two burned about 0.2 s of CPU beside the starting run.  The
limit (threadpoolctl) also covers a BLAS that ignores the variable, for the
preloads that follow (the law's warm-up solves an mp-QP); forked workers
inherit both.

At its exit (when the run that started it has ended) the forkserver lets go
of the run's stdout and stderr first: its interpreter teardown (numba's LLVM,
numpy, scipy) takes about 0.3 s, and a pipe the run writes into (a batch
log, ``| tee``) stayed open that long after pwactl itself had exited.
"""

from __future__ import annotations

import atexit
import os
import sys

os.environ["OPENBLAS_NUM_THREADS"] = "1"  # this forkserver and its workers only

import scipy.optimize  # noqa: E402,F401
import scipy.spatial  # noqa: E402,F401

import pwactl.reach.tasks  # noqa: E402,F401

from .local_workers import single_threaded_blas  # noqa: E402

#: kept for the forkserver's lifetime (the limit holds until restored)
BLAS_LIMIT = single_threaded_blas()


def _release_output():
    """Point stdout and stderr at the null device (they may be the run's pipe)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            os.dup2(null, fd)
    finally:
        os.close(null)


# The forkserver runs it when its parent has gone (after the handlers the later preloads
# register, which are quick); workers forked from here leave with os._exit, never running it.
atexit.register(_release_output)
