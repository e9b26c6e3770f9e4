"""``pwactl verify``: check what a result file claims, from the file alone.

Exact checks (LPs over whole regions, per phase): ``model`` (stored model =
model compiled from the stored spec text), ``regions`` (non-empty,
full-dimensional), ``containment`` (in the mode's domain and X), ``inputs``
(input bounds and mixed constraints under the law), ``decrease`` (one-step
image in the target or in lower layers), ``coverage`` (no holes in the
claimed K_N), ``overlaps`` (layer order keeps minimum time), ``handover``
(X_set,this ⊆ K_N,next), ``volume`` (reported volume re-estimated).
Sampled cross-checks (``samples > 0``): ``closed_loop`` and ``qp``.
A clipped law (one input, gain clipped to stored bounds) gets its own exact
``inputs`` and ``decrease`` (:mod:`pwactl.verify.clipped`).  A robust phase
(``Phase.uncertainty``) gets ``robust_decrease`` instead of ``decrease``: every
vertex model and the worst disturbance (:mod:`pwactl.verify.robust`).

Speed without samples: per-row LPs are taken in the order of a certified
outer box's slack and stop once the rest provably hold
(:func:`pwactl.verify.exact.max_over`); decrease goes through the stored
successor piece, whose cover by lower layers is the coverage check's claim
(:mod:`pwactl.verify.decrease`); coverage first tries the facet test on the
piece's own regions (:mod:`pwactl.verify.facet_cover`) and runs the full
covering test only where that does not pass.

Exactness: margins are the tested rows' own slacks in scaled coordinates (state
sets: distances; inputs: the scaled constraint at (x, u(x)); images: the
successor's distance from the set's facet), and a failure is reported only
when an exact HiGHS LP confirms it at a witness checked by direct evaluation;
see :mod:`pwactl.verify.exact` for the tolerance semantics (``VERIFY_TOL``).
Candidates the exact re-check rejects are counted in each check's
``notes["unconfirmed"]``; a solver failure on an item becomes a failure of
that check (``notes["solver_errors"]``).

Time bound: each check stops at its first certified failure (``max_failures``)
and every covering search is capped (:mod:`pwactl.verify.cover_search`); an
item whose deciding search reaches the cap fails as undecided.  ``docs/verify.md``.
"""

from __future__ import annotations

import sys
from dataclasses import replace

from .report import CheckResult, Failure, VerifyReport
from .runner import EXACT_CHECKS, SAMPLED_CHECKS, Progress, verify_objects

__all__ = ["verify", "verify_objects", "VerifyReport", "CheckResult", "Failure", "Progress",
           "EXACT_CHECKS", "SAMPLED_CHECKS"]


def verify(path, samples=0, workers=1, seed=0, progress=None, checks=None,
           max_failures=1, float32=False) -> VerifyReport:
    """Verify the result file at ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        A pwactl result file (HDF5).  Only this file is read: model,
        constraints, targets, layers and law all come from it.
    samples : int
        States per phase for the sampled cross-checks (0: exact checks only).
    workers : int
        Worker processes for the per-region checks.
    seed : int
        Seed of the sampled cross-checks.
    progress : Progress or None
        Progress display (default: none).
    checks : iterable of str, optional
        Names of the checks to run (default: all).
    max_failures : int or None
        Each check stops at its ``max_failures``-th certified failure (default 1:
        a damaged file fails fast, with the first failing item and its witness);
        None or 0 (as ``--max-failures 0``): every item of every check is evaluated.  Either way each covering
        search has a work bound (:mod:`pwactl.verify.cover_search`).
    float32 : bool
        Verify the laws as ``pwactl export --float32`` rounds them (the law the float32 C
        code runs, :mod:`pwactl.verify.float32`) instead of the stored double laws.

    Returns
    -------
    VerifyReport
        ``.passed``, ``.checks`` (name, phase, checked, failures, worst_margin,
        seconds), ``.to_json()``, ``.table()``.

    Raises
    ------
    pwactl.errors.ResultFileError
        When the file is not a complete, readable pwactl result.
    """
    from pwactl.store.reader import read_result

    stored = read_result(path)
    laws = stored.laws
    if float32:
        from .float32 import float32_laws, float32_room

        laws = float32_laws(stored.problem, laws)
    report = verify_objects(stored.problem, laws, stored.layers, samples=samples, seed=seed,
                            workers=workers, progress=progress, checks=checks,
                            source=str(path), max_failures=max_failures)
    if not float32:
        return report
    room = [] if checks is not None and "float32_margin" not in checks else \
        float32_room(stored.problem, stored.laws, laws)
    return replace(report, checks=list(report.checks) + room, tables="float32")


class _CallableModule(type(sys.modules[__name__])):
    """``pwactl.verify`` names both this package and the library function
    :func:`pwactl.verify`; importing the package replaces the function attribute
    of ``pwactl`` with the module, so the module itself is made callable
    (``pwactl.verify(path)`` works whichever of the two the name holds)."""

    def __call__(self, path, **kw):
        return verify(path, **kw)


sys.modules[__name__].__class__ = _CallableModule
