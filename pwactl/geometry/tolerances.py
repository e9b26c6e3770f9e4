"""Every numerical tolerance pwactl uses, in one place.

All geometry works on polytopes whose rows are normalised to unit Euclidean
norm (see :class:`pwactl.geometry.polytope.Polytope`), so an absolute
tolerance on ``b - A x`` is a distance in state space.  Modules import the
names below; no other module may hard-code a tolerance.

Attributes
----------
FEAS_TOL : float
    Absolute primal feasibility tolerance asked of the LP/QP backends and used
    when checking a returned solution (``A x <= b + FEAS_TOL``); also the
    acceptance slack (scaled inputs) of the input projection of
    ``pwactl.locate.inputs``.
REL_TOL : float
    Relative tolerance used where a quantity is compared to its own scale
    (e.g. two right-hand sides ``b1`` and ``b2`` are equal when
    ``|b1 - b2| <= REL_TOL * max(1, |b1|, |b2|)``).
CONTAIN_TOL : float
    Slack allowed when testing containment of a point or a polytope:
    ``x in P`` when ``A x <= b + CONTAIN_TOL``.  Slightly looser than
    ``FEAS_TOL`` so that LP round-off never flips a containment answer.  Point
    location (``ctrl.evaluate``, ``pwactl eval``, the exported C) applies it in
    the problem's scaled coordinates (``pwactl.locate.frame``): there it is a
    distance in scaled units on every axis, whatever the user's units.
    ``pwactl verify`` proves the claims on the regions relaxed by it
    (``pwactl.verify.scaled.accepted_set``): what is accepted is what is proven.
ACCEPT_SLACK : float
    Law regions are stored inset by ``CONTAIN_TOL - ACCEPT_SLACK``
    (``pwactl.law.region_law.stored_region``), so point location accepts the
    computed region relaxed by ``ACCEPT_SLACK`` (scaled units), and ``pwactl
    verify`` proves the claims there.  The slack is room for round-off: a
    minimum-time law with no margin steers onto region boundaries, and a
    successor 1e-16 outside must still be found in its layer.  It must stay tiny:
    just outside a clipped-law region the bound interval can be empty, and the
    powertrain's input then left its successor 2e5 times faster than the state
    left the region (a slack of 1e-9 failed ``decrease`` by 2.3e-4; 1e-12 is
    absorbed by its 5e-6 margin).
"""

FEAS_TOL = 1e-9
REL_TOL = 1e-9
CONTAIN_TOL = 1e-7
ACCEPT_SLACK = 1e-12
MIN_RADIUS = 1e-6
#: An ``until_covers`` set (box, set, hull, or the phase whose target is to be covered) must
#: hold a ball of this radius in the problem's scaled coordinates (every state axis of the
#: phases' X box mapped to [-1, 1]): the covering test ignores uncovered slivers of radius
#: ``MIN_RADIUS`` there, so a set not much thicker could count as covered at step 0 with none
#: of it in K_N (an independent test: x1 in [1, 1.00001] of a box [-5, 5]).
COVER_MIN_RADIUS = 5e-6
EMPTY_TOL = 1e-9
REDUNDANT_TOL = 1e-9
MERGE_TOL = 1e-6
ZERO_ROW_TOL = 1e-12
DUPLICATE_TOL = 1e-10
BIG = 1e7
LP_ITER_LIMIT = 2000

# -- simulation (pwactl/sim) ----------------------------------------------------------
#: Relative tolerance of the ODE integrator (``solve_ivp``) in ``pwactl simulate``.
ODE_RTOL = 1e-9
#: Absolute tolerance of the ODE integrator in ``pwactl simulate`` (state units).
ODE_ATOL = 1e-11

# -- the mp-QP solver (pwactl/mpqp) -----------------------------------------------------
#: First facet-stepping distance of the mp-QP exploration (parameter units).
MPQP_STEP = 1e-5
#: Smallest facet-stepping distance tried (ten times CONTAIN_TOL).
MPQP_MIN_STEP = 1e-6
#: LICQ: smallest Gram eigenvalue of the unit-norm active constraint rows.
LICQ_TOL = 1e-9
#: Relative slack / multiplier threshold for "active" at a QP solution.
ACTIVE_TOL = 1e-8

# -- the clipped law (pwactl/law/clipped_law.py) -----------------------------------------
#: A bound of a clipped law's input is stored only where it comes inside the input box by
#: more than this on its piece (scaled input units: the box is [-1, 1]); a bound never
#: tighter than the box is never the active one (the evaluation clips to the box).
BOUND_PRUNE_TOL = 1e-9
#: A clipped law's region is its piece cut by every lower/upper bound pair that comes within
#: this of admitting no input on it (scaled state units: the pair's unit-norm
#: Fourier-Motzkin row), so the region holds only states the bounds admit an input at.
PAIR_CUT_TOL = 1e-9
#: A pair DAQP finds admitting an input by less than this is re-solved by HiGHS before its
#: cut is left out (leaving one out is the unsafe direction).
PAIR_CUT_CHECK = 1e-3
#: Pieces thinner than this (Chebyshev radius, scaled) get their pair cuts by LPs, not from
#: their vertices (qhull's vertices of a sliver are not reliable).
VERTEX_MIN_RADIUS = 1e-4

# -- referenced bounds of the exported clipped law (pwactl/export/bound_refs.py) -------
#: A clipped law's bound row is exported as a reference to its successor's row when the
#: bound the row gives (under the region's mode, shifted by the region's one offset) agrees
#: with the stored bound within this over the frame's box, measured as the successor's row
#: test ``a'z+ - b`` (scaled state units, where the phase's margin is >= 1e-6).
REF_TOL = 1e-10
#: A row whose input coefficient ``a'B_z`` is below this (unit rows, scaled inputs) stays an
#: explicit bound: its side is then too close to round-off to take from a computed sign.
REF_MIN_SLOPE = 1e-9

# -- point location, volume estimate, LQ (pwactl/law/point_location.py, reach, sim) -----
#: Absolute margin (state units) by which ``pwactl verify`` widens each region's bounding
#: box before bucketing sample points, so that points accepted by the
#: ``A x <= b + CONTAIN_TOL`` test just outside a region are never lost by the bucketing.
LOCATE_BOX_MARGIN = 1e-6
#: Margin (scaled state units) by which the synthesis' volume estimate widens a piece's
#: bounding box before testing the Monte Carlo samples inside it against the piece's rows
#: (``A x <= b + CONTAIN_TOL``): only samples in the widened box are tested, so that the
#: estimate costs the samples near each piece, not all of them (same role as
#: ``LOCATE_BOX_MARGIN`` in point location).
VOLUME_BOX_MARGIN = 1e-6
#: Leak ``1 - LQ_INTEGRATOR_LEAK`` of the acceleration integrator in the *design* model of the
#: back-up LQ controller (pwactl/sim/lq.py).  The integral of an acceleration error is an
#: uncontrollable mode at exactly z = 1 (the DC gain from torque to acceleration is zero), so the
#: Riccati equation needs it moved inside the unit circle; the gain converges as the leak -> 0.
LQ_INTEGRATOR_LEAK = 1e-6

# -- verification (pwactl/verify) -------------------------------------------------------
#: ``pwactl verify --samples``: the law's u and a direct one-step QP solve (cvxpy + Clarabel)
#: agree when ``max|u_law - u_qp| <= CROSSCHECK_TOL * (1 + max|u_qp|)``, or when the law's u
#: attains the QP's optimal cost to the same relative tolerance (degenerate QPs).
CROSSCHECK_TOL = 1e-5
#: ``pwactl verify --samples``: containment slack (normalised-row distance) used when the
#: sampled closed loop locates states in regions, domains and the target; looser than
#: ``CONTAIN_TOL`` because min-time laws put successors on region boundaries and the round-off
#: of several steps accumulates.
SIM_CONTAIN_TOL = 1e-6
LP_PRIMAL_TOL = 1e-6
SAMPLE_MARGIN = 1e-5
#: Slack when the open-loop MILP's input sequence is replayed on the discrete PWA model and
#: its end state tested against the target (HiGHS' MIP feasibility tolerance times the big-M
#: scale of the powertrain rows stays below it).
MILP_REPLAY_TOL = 1e-6

# -- the vertex filter of minimal() (pwactl/geometry/operations.py) ---------------------
#: qhull vertices of a polytope C = {A x <= b} are trusted by :func:`minimal`'s vertex filter only
#: when every vertex satisfies ``A v <= b + VERTEX_TOL``; a row ``a x <= beta`` is then declared
#: redundant without an LP when ``max_v a v <= beta + REDUNDANT_TOL - VERTEX_TOL`` (stricter than the
#: LP rule, so vertex round-off can never drop a row the LP would keep).
VERTEX_TOL = 1e-11

# -- exact verification (pwactl/verify/exact.py) ----------------------------------------
#: ``pwactl verify`` exact checks: a claim fails only when a point inside the region (every
#: unit-norm row satisfied within ``VERIFY_TOL``) violates a tested row by more than
#: ``VERIFY_TOL`` in verify's scaled coordinates (each state/input axis of the union of the
#: phases' X/U mapped to [-1, 1]): a distance for state sets, the scaled constraint at
#: (x, u(x)) for input and mixed rows, the successor's distance from the set's facet for
#: images (docs/verify.md), as confirmed by an exact HiGHS LP and direct evaluation.
VERIFY_TOL = 1e-7

#: A direction ``d`` counts as parallel to a row ``a`` (the ray never meets that
#: row's hyperplane) when ``|a d| <= RAY_PARALLEL_TOL``; used by :func:`chord_limits`.
RAY_PARALLEL_TOL = 1e-14

# -- facet covering (pwactl/verify/facet_cover.py) --------------------------------------
#: ``pwactl verify`` facet covering test: a constraint row ``c`` counts as parallel to a
#: facet's hyperplane ``H`` when the part of ``c`` along ``H`` has norm below this (unit rows);
#: its ``y`` part is then round-off and is not normalised — the row is bounded over the facet's
#: extent instead (:func:`pwactl.verify.facet_cover.hyperplane_section`).
SECTION_PARALLEL_TOL = 1e-6

# -- search trees (pwactl/locate) and the mp-QP kernels (pwactl/mpqp) -------------------
#: Padding (scaled units, where the law's box is [-1, 1] per axis) of the sets whose vertices
#: stand in for a region in the search-tree construction: each region's expanded set
#: ``{A x <= b + CONTAIN_TOL}`` is enlarged by at least this and to a Chebyshev radius of at
#: least twice this before qhull enumerates it, so that the vertex hull is a strict superset
#: despite qhull's round-off; an expanded set empty by more than this is left out.
TREE_PAD = 1e-9
#: Slack (state units) of the search tree's side classification: a region is kept off a side
#: of a splitting hyperplane only when its vertices lie beyond the plane by more than this,
#: which absorbs the round-off of the vertices and of ``a x - beta`` at states in the 1e3 range.
TREE_SIDE_SLACK = 1e-9
#: The band around each splitting hyperplane of the search tree is this many times what a
#: region touching the plane from the other side reaches across it (``CONTAIN_TOL`` plus the
#: ``TREE_PAD`` padding, in state units).  A region is sent to a side only when it reaches beyond
#: the band into it (regions inside the band go to both), so neighbours across a shared facet are
#: not listed on both sides; a state inside the band of a plane on its path is located by the
#: sequential first-hit search instead, so answers are exact everywhere.
TREE_BAND = 2.0
#: A search-tree cell vertex (scaled units) lies on a splitting hyperplane when ``|a z - beta|``
#: is at most this; the round-off of repeated clipping stays far below.
TREE_CELL_TOL = 1e-12
#: Multiplier and stationarity tolerance of the compiled small-LP kernel of the mp-QP solver
#: (:mod:`pwactl.mpqp.certified_lps`, unit rows): its optimum is accepted only when the working
#: set's multipliers are ``>= -MPQP_KERNEL_DUAL_TOL`` and reproduce ``c`` to this, relative to ``|c|``.
MPQP_KERNEL_DUAL_TOL = 1e-9
#: The mp-QP solver's compiled LPs decide a comparison (redundant row, row cutting a facet) only
#: when their certified optimum is farther than this (relative, ``(1 + |threshold|)``) from the
#: threshold; nearer ones (e.g. weakly redundant rows, exactly at ``REDUNDANT_TOL``) are re-decided
#: by the status-checked DAQP path, so that both paths give the same answer.  Below ``CONTAIN_TOL``
#: (the offset of the facet-cut threshold) and above ``REDUNDANT_TOL``.
MPQP_KERNEL_MARGIN = 1e-8
#: The same for the redundancy LPs of a critical region's minimal form: a row is decided by the
#: compiled LP only when its maximum is farther than this (relative) from ``rhs + REDUNDANT_TOL``.
#: DAQP, whose answer decides the rows nearer the threshold, solves these LPs to ``LP_PRIMAL_TOL``
#: (1e-6) and keeps some rows redundant by ~1e-7 (on the powertrain law ~30 of 19 000); with this
#: margin those rows stay with DAQP and the minimal forms are the ones DAQP alone gave.
MPQP_KERNEL_REDUNDANT_MARGIN = 1e-5
#: A facet of an mp-QP critical region whose row comes from an inactive constraint ``i`` lies on
#: the boundary of the feasible parameter set (nothing to explore beyond it, no QP there) when
#: ``A_i = Σ_j c_j A_j`` over the active rows (unit rows, residual norm at most this) with every
#: ``c_j`` at most this: then ``y = (-c, 1) >= 0`` is a Farkas certificate of infeasibility for
#: every θ beyond the facet (:meth:`pwactl.mpqp.explore.Explorer._skipped_facets`).
MPQP_BOUNDARY_TOL = 1e-9
#: The mp-QP solver's compiled Chebyshev-ball LP (:func:`pwactl.mpqp.certified_lps.chebyshev_ball`)
#: decides alone only when its certified radius is farther than this (absolute, scaled units) from
#: ``MIN_RADIUS``; nearer ones (slivers about as thin as ``MIN_RADIUS``) are re-solved by the
#: status-checked DAQP path, whose answer (to ``LP_PRIMAL_TOL``) decides whether the set counts as
#: lower-dimensional, as it did before the kernel existed.
MPQP_KERNEL_RADIUS_MARGIN = 1e-5

# -- badly scaled polytopes (pwactl/geometry/ball_box.py) -------------------------------
#: DAQP solves an LP as proximal-regularised QPs and reports "optimal" with a stationarity
#: residual ``g = c + A' lam`` of about 1e-6 |x|; by weak duality its optimum is then only known to
#: a band ``|g|_1 E`` (``E`` ~ the largest |x| over the set).  :func:`chebyshev_ball` re-solves
#: (preconditioned, HiGHS) when ``E > CHEB_FRAME_SCALE`` and that band exceeds this times ``|r|``
#: (relative; the radius, e.g. its sign, is not known to this accuracy at the set's scale).
CHEB_BAND_REL = 1e-5
#: :func:`pwactl.geometry.operations.chebyshev_ball`: a re-solved radius replaces DAQP's only when
#: the two differ by more than this (absolute, state units); otherwise DAQP's answer is kept bit for
#: bit, so results change only where DAQP was measurably wrong.
CHEB_RESOLVE_TOL = 1e-9
#: :func:`pwactl.geometry.operations.chebyshev_ball` and :func:`bounding_box` trust DAQP as it stands
#: when the scale ``E`` of the set (Chebyshev: ``max(1, |x|, axis-row bounds)``; box: ``max(1, |lo|,
#: |hi|)``) is at most this: at ``E ~ 1`` its band is its accuracy in any frame (the powertrain
#: synthesis, in its scaled coordinates, has ``E <= 1.002`` at every Chebyshev call).
CHEB_FRAME_SCALE = 2.0
#: :func:`pwactl.geometry.operations.bounding_box` at a scale ``E > CHEB_FRAME_SCALE``: DAQP's sides
#: are kept only when every side's band ``|g|_1 E`` is below this times ``1 + |side|`` (relative),
#: else all sides are re-solved by HiGHS in the translated and scaled frame.
BOX_SCALED_TRUST_TOL = 1e-8
#: The translated and scaled frame ``x = x0 + D y`` of :func:`chebyshev_ball` and :func:`bounding_box`
#: (ball_box.py) takes a coordinate whose half-width is at most this times the set's scale
#: ``max(1, |centre|, largest half-width)`` as flat: it keeps ``D_j = 1`` there.  Dividing by a
#: half-width of, say, 1e-210 (a set lower-dimensional in that coordinate, up to round-off) would
#: turn unit rows into coefficients of 1e124, which HiGHS refuses as a model error.
FRAME_FLAT_REL = 1e-9
