"""Every numerical tolerance pwactl uses, in one place.

All geometry works on polytopes whose rows are normalised to unit Euclidean
norm (see :class:`pwactl.geometry.polytope.Polytope`), so an absolute
tolerance on ``b - A x`` is a distance in state space.  Modules import the
names below; no other module may hard-code a tolerance.

Attributes
----------
FEAS_TOL : float
    Absolute primal feasibility tolerance asked of the LP/QP backends and used
    when checking a returned solution (``A x <= b + FEAS_TOL``).
REL_TOL : float
    Relative tolerance used where a quantity is compared to its own scale
    (e.g. two right-hand sides ``b1`` and ``b2`` are equal when
    ``|b1 - b2| <= REL_TOL * max(1, |b1|, |b2|)``).
CONTAIN_TOL : float
    Slack allowed when testing containment of a point or a polytope:
    ``x in P`` when ``A x <= b + CONTAIN_TOL``.  Slightly looser than
    ``FEAS_TOL`` so that LP round-off never flips a containment answer.
MIN_RADIUS : float
    Chebyshev radius below which a polytope counts as lower-dimensional
    (not full-dimensional).  A set whose largest inscribed ball is thinner
    than this is treated as empty by operations that only care about
    full-dimensional pieces (set difference, covering, merging, synthesis).
EMPTY_TOL : float
    A polytope is empty when the LP ``max r s.t. A x + r <= b`` has optimum
    below ``-EMPTY_TOL`` (infeasible by more than round-off).
REDUNDANT_TOL : float
    A row ``a x <= b_i`` is redundant when ``max a x`` over the other rows is
    ``<= b_i + REDUNDANT_TOL``; weakly redundant rows (touching the polytope
    in a lower-dimensional face) are removed too.
MERGE_TOL : float
    Slack allowed when deciding that a union of polytopes is convex
    (the envelope candidate may exceed the union by at most this distance).
ZERO_ROW_TOL : float
    A row of ``A`` with Euclidean norm below this is considered zero and
    replaced by the trivial statement ``0 <= b``.
DUPLICATE_TOL : float
    Two normalised rows are duplicates when their normals differ by less
    than this in each component (then the one with the larger ``b`` goes).
BIG : float
    Bound used to box LPs that must stay bounded (e.g. the Chebyshev LP of
    an unbounded set); a value hitting it is reported as unbounded.
LP_ITER_LIMIT : int
    Iteration limit handed to the active-set LP backend before it falls
    back to HiGHS.
"""

FEAS_TOL = 1e-9
REL_TOL = 1e-9
CONTAIN_TOL = 1e-7
MIN_RADIUS = 1e-6
EMPTY_TOL = 1e-9
REDUNDANT_TOL = 1e-9
MERGE_TOL = 1e-7
ZERO_ROW_TOL = 1e-12
DUPLICATE_TOL = 1e-10
BIG = 1e7
LP_ITER_LIMIT = 2000
