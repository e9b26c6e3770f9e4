"""The LP/QP core: every small dense LP or QP pwactl solves goes through here.

Backends
--------
``daqp``
    DAQP, a dual active-set solver written for MPC: a few microseconds per
    tiny LP.  The default.
``highs``
    HiGHS through :func:`scipy.optimize.linprog` (LPs only): about a
    millisecond per call, used as the cross-check and as the fallback when
    DAQP reports anything but a clean optimum, when its returned point fails
    the feasibility check, or when its "infeasible"/"unbounded" verdict
    cannot be certified.  Those verdicts are not trusted as such (DAQP
    returns no usable certificate); :func:`certify_infeasible_or_unbounded`
    builds one with two more small DAQP LPs (a Farkas vector, or a feasible
    point plus a recession ray) and checks it in numpy — tens of
    microseconds instead of a HiGHS call.

Every result's status is checked; callers get an :class:`LPResult` whose
``status`` is one of ``"optimal"``, ``"infeasible"``, ``"unbounded"`` and
never a silent failure: if no backend can solve the problem,
:class:`~pwactl.geometry.errors.SolverError` is raised.

Calls are counted per backend (:func:`lp_counts`), so that synthesis and
verification can report how many LPs they solved.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from .errors import SolverError
from .tolerances import BIG, FEAS_TOL, LP_ITER_LIMIT, LP_PRIMAL_TOL

__all__ = ["LPResult", "solve_lp", "solve_lp_ineq", "solve_qp", "lp_counts", "reset_lp_counts",
           "certify_infeasible_or_unbounded", "OPTIMAL", "INFEASIBLE", "UNBOUNDED"]

OPTIMAL = "optimal"
INFEASIBLE = "infeasible"
UNBOUNDED = "unbounded"

_COUNTS: Counter = Counter()
_NEG_INF = -1e30  # DAQP's "no lower bound"

# DAQP exit flags (see its documentation)
_DAQP_OPTIMAL = (1, 2)
_DAQP_INFEASIBLE = -1
_DAQP_UNBOUNDED = -3


@dataclass(frozen=True, slots=True)
class LPResult:
    """Outcome of one LP or QP.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"infeasible"`` or ``"unbounded"``.
    x : numpy.ndarray or None
        Optimal point (None unless optimal).
    fun : float
        Optimal value (``+inf`` infeasible, ``-inf`` unbounded).
    dual : numpy.ndarray or None
        Multipliers of the inequality rows (then equality rows), >= 0 for
        active inequalities, when the backend provides them.
    backend : str
        Which backend produced the answer.
    """

    status: str
    x: np.ndarray | None
    fun: float
    dual: np.ndarray | None
    backend: str

    @property
    def optimal(self) -> bool:
        return self.status == OPTIMAL


def lp_counts() -> dict:
    """Number of LP/QP solves per backend since the last reset (this process)."""
    return dict(_COUNTS)


def reset_lp_counts() -> None:
    _COUNTS.clear()


def _as2d(A, n):
    if A is None:
        return np.zeros((0, n))
    A = np.asarray(A, dtype=np.float64)
    return A.reshape(-1, n)


def _prepare(n, A_ub, b_ub, A_eq, b_eq, lb, ub):
    A_ub = _as2d(A_ub, n)
    b_ub = np.zeros(0) if b_ub is None else np.asarray(b_ub, dtype=np.float64).reshape(-1)
    A_eq = _as2d(A_eq, n)
    b_eq = np.zeros(0) if b_eq is None else np.asarray(b_eq, dtype=np.float64).reshape(-1)
    if A_ub.shape[0] != b_ub.size or A_eq.shape[0] != b_eq.size:
        raise ValueError("LP constraint matrix and right-hand side differ in length")
    lb = np.full(n, -np.inf) if lb is None else np.broadcast_to(np.asarray(lb, float), (n,))
    ub = np.full(n, np.inf) if ub is None else np.broadcast_to(np.asarray(ub, float), (n,))
    return A_ub, b_ub, A_eq, b_eq, lb, ub


def _feasible(x, A_ub, b_ub, A_eq, b_eq, lb, ub):
    tol = 1e3 * FEAS_TOL
    scale = 1.0 + np.abs(x).max(initial=0.0)
    ok = True
    if A_ub.shape[0]:
        ok &= bool(np.all(A_ub @ x <= b_ub + tol * (1.0 + np.abs(b_ub)) * scale))
    if A_eq.shape[0]:
        ok &= bool(np.all(np.abs(A_eq @ x - b_eq) <= tol * (1.0 + np.abs(b_eq)) * scale))
    ok &= bool(np.all(x >= lb - tol * scale) and np.all(x <= ub + tol * scale))
    return ok


def _daqp(H, c, A_ub, b_ub, A_eq, b_eq, lb, ub):
    import daqp

    n = c.size
    A = np.ascontiguousarray(np.vstack([A_ub, A_eq]))
    bu = np.concatenate([np.where(np.isfinite(ub), ub, 1e30), b_ub, b_eq])
    bl = np.concatenate([np.where(np.isfinite(lb), lb, _NEG_INF),
                         np.full(b_ub.size, _NEG_INF), b_eq])
    sense = np.zeros(bu.size, dtype=np.int32)
    sense[n + b_ub.size:] = 5
    if A.shape[0] == 0:  # DAQP needs at least one general row
        A = np.zeros((1, n))
        bu = np.append(bu, 1.0)
        bl = np.append(bl, _NEG_INF)
        sense = np.append(sense, np.int32(0))
    Hm = np.zeros((n, n)) if H is None else np.ascontiguousarray(H, dtype=np.float64)
    x, fval, flag, info = daqp.solve(Hm, np.ascontiguousarray(c), A, np.ascontiguousarray(bu),
                                     np.ascontiguousarray(bl), sense, iter_limit=LP_ITER_LIMIT,
                                     primal_tol=LP_PRIMAL_TOL)
    _COUNTS["daqp"] += 1
    if flag in _DAQP_OPTIMAL:
        x = np.asarray(x, dtype=np.float64)
        if np.all(np.isfinite(x)) and _feasible(x, A_ub, b_ub, A_eq, b_eq, lb, ub):
            lam = np.asarray(info["lam"], dtype=np.float64)[n:n + b_ub.size + b_eq.size]
            # DAQP's reported value includes its proximal term: recompute it.
            fun = float(c @ x) if H is None else float(0.5 * x @ H @ x + c @ x)
            return LPResult(OPTIMAL, x, fun, np.abs(lam), "daqp")
        return None
    if flag == _DAQP_INFEASIBLE:
        return LPResult(INFEASIBLE, None, np.inf, None, "daqp")
    if flag == _DAQP_UNBOUNDED and H is None:
        return LPResult(UNBOUNDED, None, -np.inf, None, "daqp")
    return None


#: what HiGHS is asked next when it ends without a verdict (status 4: numerical difficulties)
HIGHS_RETRIES = (("highs-ds", {"presolve": False}), ("highs-ipm", {"presolve": False}))


def _highs(c, A_ub, b_ub, A_eq, b_eq, lb, ub):
    from scipy.optimize import linprog

    def run(method, options=None):
        _COUNTS["highs"] += 1
        return linprog(c, A_ub=A_ub if A_ub.shape[0] else None,
                       b_ub=b_ub if b_ub.size else None,
                       A_eq=A_eq if A_eq.shape[0] else None, b_eq=b_eq if b_eq.size else None,
                       bounds=list(zip(np.where(np.isfinite(lb), lb, None),
                                       np.where(np.isfinite(ub), ub, None))),
                       method=method, options=options)

    res = run("highs")
    # HiGHS' "model status unknown" (numerical trouble, seen on badly scaled 4-5 variable LPs
    # of long syntheses): the dual simplex without presolve, then the interior point method
    for method, options in HIGHS_RETRIES:
        if res.status in (0, 2, 3):
            break
        res = run(method, options)
    if res.status not in (0, 2, 3) and _infeasible_by(A_ub, b_ub, A_eq, b_eq, lb, ub) > FEAS_TOL:
        return LPResult(INFEASIBLE, None, np.inf, None, "highs")
    if res.status == 0:
        dual = None
        if A_ub.shape[0] or A_eq.shape[0]:
            parts = []
            if A_ub.shape[0]:
                parts.append(-np.asarray(res.ineqlin.marginals))
            if A_eq.shape[0]:
                parts.append(np.abs(np.asarray(res.eqlin.marginals)))
            dual = np.concatenate(parts)
        return LPResult(OPTIMAL, np.asarray(res.x, dtype=np.float64), float(res.fun), dual, "highs")
    if res.status == 2:
        return LPResult(INFEASIBLE, None, np.inf, None, "highs")
    if res.status == 3:
        return LPResult(UNBOUNDED, None, -np.inf, None, "highs")
    raise SolverError(f"HiGHS failed on an LP with {c.size} variables and "
                      f"{A_ub.shape[0] + A_eq.shape[0]} rows: {res.message}")


def _infeasible_by(A_ub, b_ub, A_eq, b_eq, lb, ub) -> float:
    """How far the constraints are from feasible: ``min t`` with every row relaxed by ``t``
    (``t >= -1``; always feasible and bounded), or ``-inf`` when HiGHS cannot solve even that.

    HiGHS answered "model status unknown" after every retry on a 5-variable LP of a robust
    synthesis that is infeasible by 5e-4 (this LP finds that at once); the answer is then
    INFEASIBLE, proven by this LP's optimum."""
    from scipy.optimize import linprog

    n = A_ub.shape[1] if A_ub.ndim == 2 else A_eq.shape[1]
    rows = [np.hstack([A_ub, -np.ones((A_ub.shape[0], 1))])]
    rhs = [b_ub]
    if A_eq.shape[0]:
        rows += [np.hstack([A_eq, -np.ones((A_eq.shape[0], 1))]),
                 np.hstack([-A_eq, -np.ones((A_eq.shape[0], 1))])]
        rhs += [b_eq, -b_eq]
    _COUNTS["highs"] += 1
    res = linprog(np.r_[np.zeros(n), 1.0], A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=list(zip(np.where(np.isfinite(lb), lb, None),
                                  np.where(np.isfinite(ub), ub, None))) + [(-1.0, None)],
                  method="highs")
    return float(res.fun) if res.status == 0 else -np.inf


def solve_lp(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, lb=None, ub=None,
             backend="auto") -> LPResult:
    """Minimise ``c'x`` s.t. ``A_ub x <= b_ub``, ``A_eq x = b_eq``, ``lb <= x <= ub``.

    Parameters
    ----------
    c : array_like, shape (n,)
    A_ub, b_ub, A_eq, b_eq : array_like, optional
    lb, ub : array_like or None
        Variable bounds; ``None`` means free.
    backend : {"auto", "daqp", "highs"}
        ``"auto"`` tries DAQP and falls back to HiGHS when DAQP reports
        trouble or returns a point that fails the feasibility check; DAQP's
        infeasible/unbounded verdicts are accepted only with a certificate
        checked in numpy (:func:`certify_infeasible_or_unbounded`), else
        HiGHS decides;
        ``"daqp"`` raises :class:`SolverError` instead of falling back.

    Returns
    -------
    LPResult
        With status checked; feasibility of an optimal point is verified to
        ``1e3 * FEAS_TOL`` (relative).
    """
    c = np.asarray(c, dtype=np.float64).reshape(-1)
    if backend == "auto" and A_eq is None and b_eq is None and lb is None and ub is None \
            and A_ub is not None and b_ub is not None:
        A = np.asarray(A_ub, dtype=np.float64)
        if A.ndim == 2 and A.shape[0] and A.shape[1] == c.size:
            b = np.asarray(b_ub, dtype=np.float64).reshape(-1)
            if b.size != A.shape[0]:
                raise ValueError("LP constraint matrix and right-hand side differ in length")
            return solve_lp_ineq(c, A, b)  # the common case: no equalities, no bounds
    A_ub, b_ub, A_eq, b_eq, lb, ub = _prepare(c.size, A_ub, b_ub, A_eq, b_eq, lb, ub)
    if backend == "highs":
        return _highs(c, A_ub, b_ub, A_eq, b_eq, lb, ub)
    if backend not in ("auto", "daqp"):
        raise ValueError(f"unknown LP backend {backend!r}")
    res = _daqp(None, c, A_ub, b_ub, A_eq, b_eq, lb, ub)
    if res is not None and (res.status == OPTIMAL or backend == "daqp"):
        return res
    if backend == "daqp":
        raise SolverError("DAQP could not solve the LP")
    if res is not None:  # DAQP says infeasible/unbounded: accept it only with a certificate
        fin_lb, fin_ub = np.isfinite(lb), np.isfinite(ub)
        eye = np.eye(c.size)
        A = np.vstack([A_ub, A_eq, -A_eq, eye[fin_ub], -eye[fin_lb]])
        if A.shape[0]:
            b = np.concatenate([b_ub, b_eq, -b_eq, ub[fin_ub], -lb[fin_lb]])
            cert = certify_infeasible_or_unbounded(c, A, b)
            if cert is not None:
                return cert
    return _highs(c, A_ub, b_ub, A_eq, b_eq, lb, ub)


_FAST_FEAS = 1e3 * FEAS_TOL  # absolute violation accepted without the relative check
_ZERO_H: dict = {}
_LOWER: dict = {}
_SENSE: dict = {}


def _workspace(n, m):
    """Per-shape scratch arrays for the fast path (never modified by DAQP)."""
    H = _ZERO_H.get(n)
    if H is None:
        H = _ZERO_H[n] = np.zeros((n, n))
    bl = _LOWER.get(m)
    if bl is None:
        bl = _LOWER[m] = np.full(m, _NEG_INF)
        _SENSE[m] = np.zeros(m, dtype=np.int32)
    return H, bl, _SENSE[m]


def _daqp_defaults_suffice():
    """True when DAQP's default settings are the ones we ask for (then no keywords are passed:
    setting them costs ~2 µs per call).  The iteration limit only has to be at least ours."""
    try:
        import daqp

        d = daqp.Model().settings
        return d["primal_tol"] == LP_PRIMAL_TOL and d["iter_limit"] >= LP_ITER_LIMIT
    except Exception:  # an older DAQP without Model: keep the keywords
        return False


def _daqp_call(H, c, A, b, bl, sense):
    """One DAQP solve with our settings; read-only/odd-layout arrays are copied (DAQP needs
    writable C-contiguous float64 buffers; it does not modify them)."""
    try:
        if _PLAIN:
            return _daqp_solve(H, c, A, b, bl, sense)
        return _daqp_solve(H, c, A, b, bl, sense, iter_limit=LP_ITER_LIMIT,
                           primal_tol=LP_PRIMAL_TOL)
    except ValueError:  # read-only buffer, non-contiguous array or wrong dtype
        A = np.array(A, dtype=np.float64, order="C")
        b = np.array(b, dtype=np.float64).reshape(-1)
        c = np.array(c, dtype=np.float64).reshape(-1)
        return _daqp_solve(H, c, A, b, bl, sense, iter_limit=LP_ITER_LIMIT,
                           primal_tol=LP_PRIMAL_TOL)


def solve_lp_ineq(c, A, b) -> LPResult:
    """Fast path: minimise ``c'x`` s.t. ``A x <= b`` (no equalities, no bounds).

    Same semantics, status checking and counting as :func:`solve_lp`
    (``backend="auto"``), with a fraction of its Python overhead: ``A`` should
    be a float64 (m, n) array with ``m >= 1`` (a read-only or non-contiguous
    array is copied; inputs are never modified), ``c`` and ``b`` float64
    vectors.  An optimal point is accepted only when
    ``A x <= b + 1e3 FEAS_TOL (1 + |b|)(1 + max|x|)``; otherwise the LP is
    re-solved by HiGHS.  DAQP's "infeasible"/"unbounded" verdicts are
    accepted only with a certificate checked in numpy (see
    :func:`certify_infeasible_or_unbounded`); without one HiGHS decides.
    DAQP's dual is returned as ``dual`` (absolute values of the row
    multipliers).
    """
    m, n = A.shape
    if m == 0:
        return solve_lp(c, A, b)
    H, bl, sense = _workspace(n, m)
    x, _, flag, info = _daqp_call(H, c, A, b, bl, sense)
    _COUNTS["daqp"] += 1
    if flag == 1 or flag == 2:
        d = A.dot(x)
        d -= b
        viol = d.max()  # NaN in x makes every comparison below false
        if viol <= _FAST_FEAS or (np.all(np.isfinite(x)) and np.all(
                d <= 1e3 * FEAS_TOL * (1.0 + np.abs(b)) * (1.0 + np.abs(x).max()))):
            return LPResult(OPTIMAL, x, float(c.dot(x)), np.abs(info["lam"]), "daqp")
    elif flag == _DAQP_INFEASIBLE or flag == _DAQP_UNBOUNDED:
        A = np.asarray(A, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64).reshape(-1)
        c = np.asarray(c, dtype=np.float64).reshape(-1)
        res = certify_infeasible_or_unbounded(c, A, b)
        if res is not None:
            return res
    # anything else (iteration limit, bad point, uncertified verdict) is decided by HiGHS
    return _highs(c, A, b, np.zeros((0, n)), np.zeros(0), np.full(n, -np.inf), np.full(n, np.inf))


def _clean_null(M, v, J):
    """Project ``v[J]`` onto the null space of ``M[J].T`` (SVD, relative rank 1e-10);
    returns the full-length vector (zero outside ``J``) or None when the null space is trivial."""
    MJ = M[J]
    _, S, Vt = np.linalg.svd(MJ.T, full_matrices=True)
    rank = int(np.count_nonzero(S > 1e-10 * max(S.max(initial=0.0), 1e-300)))
    N = Vt[rank:]
    if N.shape[0] == 0:
        return None
    out = np.zeros(M.shape[0])
    out[J] = N.T @ (N @ v[J])
    return out


def certify_infeasible_or_unbounded(c, A, b):
    """Decide an LP ``min c'x, A x <= b`` that DAQP called infeasible or unbounded, cheaply.

    Returns an :class:`LPResult` (backend ``"daqp-cert"``) when a certificate
    checks out in numpy, else None (then HiGHS decides).  Two small DAQP LPs,
    no HiGHS call:

    1. Phase one ``min t  s.t.  A x - |a_i| t <= b,  t >= -1`` (always feasible
       and bounded).  If ``t* > 0``, its row multipliers are cleaned (projected
       onto the null space of ``A_J'`` for the rows ``J`` with a positive
       multiplier) into a Farkas vector ``λ >= 0``; INFEASIBLE is returned when
       ``-b'λ > λ'δ + ‖A'λ‖₁ BIG`` with ``δ = 1e3 FEAS_TOL (1 + |b|)`` — then
       no ``x`` with ``‖x‖∞ <= BIG`` satisfies ``A x <= b + δ`` (for any such
       x, ``(A'λ)'x <= b'λ + λ'δ``): infeasible by more than the tolerance at
       which an optimal point is accepted, so the two verdicts never meet.
    2. If ``t* <= 0`` the phase-one point ``x_f`` is feasible (checked to
       ``1e3 FEAS_TOL``); then ``min c'd  s.t.  A d <= 0,  -1 <= d <= 1``, and
       the optimal ``d`` is cleaned onto the null space of its active rows.
       UNBOUNDED is returned when ``c'd < -1e-9 ‖c‖₁`` and
       ``max(A d) BIG <= 1e3 FEAS_TOL``: the ray ``x_f + s d``, ``0 <= s <= BIG``,
       stays feasible within ``2e3 FEAS_TOL`` while the objective falls
       without bound on that scale.
    """
    m, n = A.shape
    norms = np.sqrt(np.einsum("ij,ij->i", A, A))
    Ap = np.zeros((m + 1, n + 1))
    Ap[:m, :n] = A
    Ap[:m, n] = -norms
    Ap[m, n] = -1.0
    bp = np.empty(m + 1)
    bp[:m] = b
    bp[m] = 1.0
    cp = np.zeros(n + 1)
    cp[n] = 1.0
    H, bl, sense = _workspace(n + 1, m + 1)
    x, _, flag, info = _daqp_call(H, cp, Ap, bp, bl, sense)
    _COUNTS["daqp"] += 1
    if flag not in _DAQP_OPTIMAL or not np.all(np.isfinite(x)):
        return None
    t = x[n]
    if t > 0:
        lam0 = np.abs(np.asarray(info["lam"], dtype=np.float64)[:m])
        top = max(lam0.max(initial=0.0), 1e-300)
        for rel in (1e-12, 1e-6, 1e-3):  # support of the multipliers, ignoring proximal noise
            J = np.flatnonzero(lam0 > rel * top)
            lam = _clean_null(A, lam0, J) if J.size else None
            if lam is None or np.any(lam < 0):
                continue
            beta = float(b @ lam)
            resid = float(np.abs(A.T @ lam).sum())
            slack = float(lam @ (_FAST_FEAS * (1.0 + np.abs(b))))
            if -beta > slack + resid * BIG:
                return LPResult(INFEASIBLE, None, np.inf, None, "daqp-cert")
        return None
    xf = x[:n]
    if not np.all(A @ xf <= b + _FAST_FEAS * (1.0 + np.abs(b))):
        return None
    # recession direction: min c'd, A d <= 0, -1 <= d <= 1
    eye = np.eye(n)
    Ad = np.vstack([A, eye, -eye])
    bd = np.concatenate([np.zeros(m), np.ones(2 * n)])
    H, bl, sense = _workspace(n, m + 2 * n)
    d, _, flag, _ = _daqp_call(H, np.array(c, dtype=np.float64), Ad, bd, bl, sense)
    _COUNTS["daqp"] += 1
    if flag not in _DAQP_OPTIMAL or not np.all(np.isfinite(d)):
        return None
    J = np.flatnonzero(A @ d >= -1e-6 * norms)  # rows (nearly) active at d
    if J.size:
        _, S, Vt = np.linalg.svd(A[J], full_matrices=False)
        rank = int(np.count_nonzero(S > 1e-10 * max(S.max(initial=0.0), 1e-300)))
        R = Vt[:rank]
        d = d - R.T @ (R @ d)  # onto {A_J d = 0}
    cn = float(np.abs(c).sum())
    dn = float(np.abs(d).max(initial=0.0))
    if cn > 0 and dn > 0 and float(c @ d) < -1e-9 * cn * dn \
            and float((A @ d).max()) * BIG <= _FAST_FEAS * dn:
        return LPResult(UNBOUNDED, None, -np.inf, None, "daqp-cert")
    return None


def _daqp_solve(*args, **kwargs):
    global _daqp_solve
    import daqp

    _daqp_solve = daqp.solve
    return daqp.solve(*args, **kwargs)


_PLAIN = _daqp_defaults_suffice()


def solve_qp(H, f, A_ub=None, b_ub=None, A_eq=None, b_eq=None, lb=None, ub=None,
             backend="auto") -> LPResult:
    """Minimise ``0.5 x'Hx + f'x`` under the same constraints as :func:`solve_lp`.

    ``H`` must be symmetric positive definite.  DAQP first; when it fails,
    Clarabel through cvxpy (slow, but independent).
    """
    f = np.asarray(f, dtype=np.float64).reshape(-1)
    H = np.asarray(H, dtype=np.float64)
    A_ub, b_ub, A_eq, b_eq, lb, ub = _prepare(f.size, A_ub, b_ub, A_eq, b_eq, lb, ub)
    if backend in ("auto", "daqp"):
        res = _daqp(H, f, A_ub, b_ub, A_eq, b_eq, lb, ub)
        if res is not None:
            return res
        if backend == "daqp":
            raise SolverError("DAQP could not solve the QP")
    return _clarabel_qp(H, f, A_ub, b_ub, A_eq, b_eq, lb, ub)


def _clarabel_qp(H, f, A_ub, b_ub, A_eq, b_eq, lb, ub):
    import cvxpy as cp

    n = f.size
    x = cp.Variable(n)
    cons = []
    if A_ub.shape[0]:
        cons.append(A_ub @ x <= b_ub)
    if A_eq.shape[0]:
        cons.append(A_eq @ x == b_eq)
    if np.any(np.isfinite(lb)):
        i = np.isfinite(lb)
        cons.append(x[i] >= lb[i])
    if np.any(np.isfinite(ub)):
        i = np.isfinite(ub)
        cons.append(x[i] <= ub[i])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(H)) + f @ x), cons)
    prob.solve(solver=cp.CLARABEL)
    _COUNTS["clarabel"] += 1
    if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        dual = None
        if cons and A_ub.shape[0]:
            dual = np.asarray(cons[0].dual_value, dtype=np.float64)
        return LPResult(OPTIMAL, np.asarray(x.value, dtype=np.float64), float(prob.value), dual,
                        "clarabel")
    if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return LPResult(INFEASIBLE, None, np.inf, None, "clarabel")
    raise SolverError(f"Clarabel failed on a QP with {n} variables: {prob.status}")
