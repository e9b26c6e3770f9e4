"""Generation of self-contained C99 controller code from explicit laws.

The generated ``.c`` / ``.h`` pair depends on nothing but ``<stdint.h>``, uses
no dynamic memory and no global mutable state (re-entrant).  Per phase it has

- ``int pwactl_eval[_PHASE](const double x[PWACTL_N], double u[PWACTL_M])``:
  binary search tree (:mod:`pwactl.locate`), returns the region
  index (ascending layer order, as in the result file) or ``-1`` outside the
  controllable set; ``u`` (the law's input brought into the admissible inputs,
  :mod:`pwactl.locate.inputs`) is written only when the return value is ``>= 0``
  (left untouched otherwise).  A state with a NaN component is outside.
- ``int pwactl_eval[_PHASE]_sequential(...)``: the same answer by plain
  first-hit search over all regions (for comparison and as a reference);
- ``int pwactl_layer[_PHASE](int region)``: steps to the target of a region;
- ``int pwactl_in_target[_PHASE](x)``, ``int pwactl_state_layer[_PHASE](x, region)``:
  whether ``x`` is in the target; its steps to the target (0 in the target).

Naming: with one phase (or ``phase=`` given) the functions carry no suffix;
exporting several phases at once suffixes every function with the phase name
(made a C identifier).  Point test, in the problem's scaled coordinates
``z = (x - centre) / scale`` (:mod:`pwactl.locate.frame`): ``x`` is in region ``r``
when every row (unit-norm in ``z``) satisfies ``a'z - b <= PWACTL_TOL`` with
``PWACTL_TOL = CONTAIN_TOL``, exactly as ``ctrl.evaluate``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from pwactl.errors import PwactlError
from pwactl.geometry.polytope import Polytope
from pwactl.geometry.tolerances import CONTAIN_TOL, FEAS_TOL
from pwactl.locate import SearchTree, build_search_tree
from pwactl.locate.frame import LocateFrame, problem_scaling
from pwactl.locate.inputs import AdmissibleInputs
from pwactl.scaling import Scaling

from .c_inputs import input_projection_code
from pwactl.locate.hyperplanes import pool_hyperplanes

from .bound_refs import bounds_from_rows, merge_shift, reference_bounds
from .float32 import FLOAT32_UNIT, round_box_outward, rounded_law

__all__ = ["PhaseExport", "prepare_phase", "generate_c"]


@dataclass(frozen=True, eq=False)
class PhaseExport:
    """One phase ready for code generation: the (possibly float32-rounded) law, its tree (in
    the frame's coordinates), the admissible inputs and the target (rows in ``z``).  With
    ``float32`` the law's regions are the rounded rows in ``z`` (the tree's)."""

    name: str
    symbol: str
    law: object
    tree: SearchTree
    float32: bool
    frame: LocateFrame
    inputs: AdmissibleInputs
    target_A: np.ndarray
    target_b: np.ndarray
    bound_refs: object = None
    row_codes: np.ndarray | None = None
    #: With ``float32``: per input, the most a region's ``G`` was moved back inside the input
    #: rows after rounding (:func:`~pwactl.export.float32.gains_inside_inputs`); the header's
    #: error bound adds it.
    gain_shift: np.ndarray | None = None


#: Stands in for an infinite group-box bound in the tables (float32-representable).
_NO_STATE = 3.0e38
#: Stands in for an infinite input bound (the largest finite double).
_DBL_MAX = float(np.finfo(np.float64).max)


#: A definition at file scope in the generated code: its name, before ``[`` or ``(``.
_DEFINITION = re.compile(r"^(?:static\s+)?(?:const\s+)?[A-Za-z_]\w*\s+\**([A-Za-z_]\w*)\s*[\[(]",
                         re.MULTILINE)


def _doubly_defined(code: str) -> list:
    """Names that ``code`` defines more than once at file scope."""
    names = _DEFINITION.findall(code)
    return sorted({n for n in names if names.count(n) > 1})


def c_identifier(name: str) -> str:
    """A C identifier made of ``name`` (other characters become ``_``)."""
    s = re.sub(r"[^0-9A-Za-z_]", "_", name)
    return s if s and not s[0].isdigit() else "p_" + s


def prepare_phase(name, law, float32=False, problem=None, **tree_options) -> PhaseExport:
    """Round (optionally) and build the search tree of one phase's law.

    ``problem`` (the result's :class:`~pwactl.model.Problem`) gives the coordinates of point
    location (its scaled coordinates), the phase's admissible inputs and its target; without
    it (a bare law) the frame is the identity, the inputs are unconstrained and no state is
    in a target.  A clipped law's tree gets ``leaf_rows =
    pwactl.locate.build.CLIPPED_LEAF_ROWS`` unless ``tree_options`` say otherwise."""
    n, m = law.regions.dim, law.G.shape[1]
    if problem is not None:
        sc = problem_scaling(problem)
        ph = next((p for p in problem.phases if p.name == law.phase), None)
    else:
        ph = None
        sc = Scaling(np.zeros(n), np.ones(n), np.zeros(m), np.ones(m))
    frame = LocateFrame.of_scaling(sc)
    if ph is not None:
        inputs = AdmissibleInputs(ph.constraints, n, m, sc)
        target_A, target_b = frame.rows(ph.target.A, ph.target.b)
    else:
        inputs = AdmissibleInputs(Polytope(np.zeros((0, n + m)), np.zeros(0)), n, m, sc)
        target_A, target_b = np.zeros((0, n)), np.zeros(0)
    law_z = replace(law, regions=frame.stack(law.regions))
    refs = reference_bounds(law_z, problem, frame)
    if float32:
        # rounded in the frame's coordinates, where the tables live (the tree is built on
        # the rounded rows, and referenced bounds are recomputed from them, so the code is
        # exactly the controller of the rounded law)
        stored_G = np.asarray(law.G, dtype=np.float64)
        law, refs = rounded_law(law_z, refs, frame, problem)
        law_z = law
        gain_shift = np.max(np.abs(np.asarray(law.G) - stored_G.astype(np.float32)), axis=0,
                            initial=0.0)
        tree = replace(build_search_tree(law, **tree_options), frame=frame)
    else:
        gain_shift = None
        tree = build_search_tree(law, frame=frame, **tree_options)
        if refs is not None:  # the bounds the code computes (its intervals hold the stored ones)
            bounds, refs = bounds_from_rows(law_z, refs, frame, merge=merge_shift(tree.pool))
            law = replace(law, bounds=bounds)
    row_codes = None
    if refs is not None:
        pool = pool_hyperplanes(law_z.regions)  # the tree's pool, before it orders each region's rows
        if not (np.array_equal(pool.a, tree.pool.a) and np.array_equal(pool.b, tree.pool.b)):
            raise AssertionError("the search tree's hyperplanes are not the law's rows")
        row_codes = pool.refs
    if float32:
        # every bound that rejects states is rounded outward, so the float tables reject
        # nothing the double ones accept
        lo, hi = round_box_outward(tree.box_lo, tree.box_hi)
        finite = np.isfinite(tree.group_lo) & np.isfinite(tree.group_hi)
        glo, ghi = round_box_outward(np.where(finite, tree.group_lo, 0.0),
                                     np.where(finite, tree.group_hi, 0.0))
        ext32 = tree.group_hull_ext.astype(np.float32)
        ext32 = np.where(ext32.astype(np.float64) < tree.group_hull_ext,
                         np.nextafter(ext32, np.float32(np.inf)), ext32)
        tree = replace(tree, box_lo=lo, box_hi=hi,
                       group_lo=np.where(finite, glo, tree.group_lo),
                       group_hi=np.where(finite, ghi, tree.group_hi),
                       group_hull_ext=ext32.astype(np.float64))
    return PhaseExport(name=name, symbol=c_identifier(name), law=law, tree=tree, float32=float32,
                       frame=frame, inputs=inputs, target_A=target_A, target_b=target_b,
                       bound_refs=refs, row_codes=row_codes, gain_shift=gain_shift)


def _index_type(values, signed=False):
    v = np.asarray(values, dtype=np.int64)
    lo, hi = (int(v.min()), int(v.max())) if v.size else (0, 0)
    if signed:
        return ("int16_t", 2) if -32768 <= lo and hi <= 32767 else ("int32_t", 4)
    return ("uint16_t", 2) if hi <= 65535 else ("uint32_t", 4)


def _entry_tables(region, mask, mask_bytes):
    """``(regions, masks, pair)``: the leaf entries as they are (``pair`` None), or, when
    that takes fewer bytes, the distinct (region, mask) pairs (first-seen order) and each
    entry's index ``pair`` into them (entries repeat across leaves: neighbouring cells
    test the same rows of a region)."""
    keys = {}
    pair = np.array([keys.setdefault((int(r), int(m)), len(keys))
                     for r, m in zip(region, mask)], dtype=np.int64)
    first = np.zeros(len(keys), dtype=np.int64)
    first[pair[::-1]] = np.arange(pair.size)[::-1]
    region_bytes = _index_type(region)[1]
    direct = region.size * (region_bytes + mask_bytes)
    paired = pair.size * _index_type(pair)[1] + first.size * (region_bytes + mask_bytes)
    if paired >= direct:
        return region, mask, None
    return region[first], mask[first], pair


def _fmt(v, as_float):
    if as_float:
        return [f"{float(np.float32(x))!r}f" if np.isfinite(x) else "0.0f" for x in v]
    return [repr(float(x)) for x in v]


class _Tables:
    def __init__(self, scalar):
        self.scalar = scalar
        self.parts = []
        self.bytes = 0
        self.group = "location"
        self.bytes_by_group = {}

    def array(self, name, values, ctype=None, size=None, comment="", double=False,
              single=False):
        values = np.asarray(values).reshape(-1)
        if single:  # values that are float32 already (the tree's bands): float in either mode
            items = _fmt(values, True)
            ctype, size = "float", 4
        elif double:   # frame, target and input tables: always double; +-inf as +-DBL_MAX
            values = np.clip(np.asarray(values, dtype=np.float64), -_DBL_MAX, _DBL_MAX)
            items = [repr(float(x)) for x in values]
            ctype, size = "double", 8
        elif ctype is None:
            items = _fmt(values, self.scalar == "float")
            ctype, size = self.scalar, 4 if self.scalar == "float" else 8
        else:  # integers; unsigned 64-bit masks need the suffix above 2^63 - 1
            suffix = "u" if ctype.startswith("uint") else ""
            items = [f"{int(x)}{suffix}" for x in values]
        if not items:  # C forbids empty arrays: one unused element
            items = ["0"]
            comment = (comment + " " if comment else "") + "(empty; one unused element)"
        self.bytes += size * len(items)
        self.bytes_by_group[self.group] = self.bytes_by_group.get(self.group, 0) + size * len(items)
        lines = []
        for s in range(0, len(items), 8):
            lines.append("    " + ", ".join(items[s:s + 8]) + ",")
        c = f"/* {comment} */\n" if comment else ""
        self.parts.append(f"{c}static const {ctype} {name}[{len(items)}] = {{\n"
                          + "\n".join(lines) + "\n};\n")


def _phase_code(p: PhaseExport, suffix: str, scalar: str):
    """Tables and functions of one phase; returns (code, table bytes, bytes by part)."""
    t, law, pool, s = p.tree, p.law, p.tree.pool, p.symbol
    T = _Tables(scalar)
    n = t.dim
    hp = np.hstack([pool.a, pool.b[:, None]]) if pool.count else np.zeros((0, n + 1))
    T.group = "location"
    T.array(f"{s}_hp", hp, comment=f"{pool.count} hyperplanes: a[0..N-1], b (a'x <= b)")
    rt, rs = _index_type(pool.refs)
    T.array(f"{s}_reg_ref", pool.refs, rt, rs, "region rows: 2*h + flip; flip: -(a'x - b) <= 0")
    ot, os_ = _index_type(pool.offsets)
    T.array(f"{s}_reg_off", pool.offsets, ot, os_, "region r: reg_ref[reg_off[r] .. reg_off[r+1]-1]")
    T.group = "law"
    T.array(f"{s}_F", law.F, comment="u = F[r] x + G[r]; F[r] is M x N row-major")
    T.array(f"{s}_G", law.G)
    lt, ls = _index_type(law.layer, signed=True)
    T.array(f"{s}_layer", law.layer, lt, ls, "layer (steps to the target) of each region")
    clip = ""
    if law.bounds is not None:
        T.group, T.m = "bounds", law.G.shape[1]
        clip = _bounds_code(T, s, law.bounds, n, refs=p.bound_refs, row_codes=p.row_codes,
                            mode=law.mode)
    T.group = "location"
    box = np.concatenate([t.box_lo, t.box_hi])
    # a law without regions has the empty box lo = +inf, hi = -inf: no state is in it
    box = np.where(np.isfinite(box), box, np.where(box > 0, _NO_STATE, -_NO_STATE))
    T.array(f"{s}_box", box, comment="root box: lo[N], hi[N] (in z)")
    pt, ps = _index_type(t.node_plane)
    T.array(f"{s}_node_plane", t.node_plane, pt, ps, "node -> hyperplane; a'x <= b goes left")
    T.array(f"{s}_node_band", t.node_band, single=True,
            comment="|a'x - b| <= band: x is in the plane's band, located sequentially")
    ct, cs = _index_type(t.node_child, signed=True)
    T.array(f"{s}_node_child", t.node_child, ct, cs, "left, right: >= 0 node, < 0 leaf (-c-1)")
    glt, gls = _index_type(t.group_leaf_offsets)
    T.array(f"{s}_gleaf_off", t.group_leaf_offsets, glt, gls,
            "group leaf l: groups gleaf_grp[gleaf_off[l] .. gleaf_off[l+1]-1]")
    gt, gs = _index_type(t.group_entry)
    T.array(f"{s}_gleaf_grp", t.group_entry, gt, gs, "candidate groups per group leaf, ascending")
    grt, grs = _index_type(t.group_root, signed=True)
    T.array(f"{s}_grp_root", t.group_root, grt, grs, "group g: root code of its region tree")
    gbox = np.hstack([t.group_lo, t.group_hi]) if t.group_root.size else np.zeros((0, 2 * n))
    # an empty group (no region left) has lo = +inf, hi = -inf: a box no state is in
    gbox = np.where(np.isfinite(gbox), gbox, np.where(gbox > 0, _NO_STATE, -_NO_STATE))
    T.array(f"{s}_grp_box", gbox, comment="group g: box lo[N], hi[N] (skip the group outside)")
    hot, hos = _index_type(t.group_hull_offsets)
    T.array(f"{s}_grp_hull_off", t.group_hull_offsets, hot, hos,
            "group g: hull rows grp_hull_ref[grp_hull_off[g] .. grp_hull_off[g+1]-1]")
    hrt, hrs = _index_type(t.group_hull_ref)
    T.array(f"{s}_grp_hull_ref", t.group_hull_ref, hrt, hrs, "hull rows: 2*h + flip")
    T.array(f"{s}_grp_hull_ext", t.group_hull_ext,
            comment="s (a'x - b) > ext: no region of the group holds x")
    lot, los = _index_type(t.leaf_offsets)
    T.array(f"{s}_leaf_off", t.leaf_offsets, lot, los, "leaf l: entries leaf_off[l] .. leaf_off[l+1]-1")
    W = int(t.mask_bits)
    mt, ms = {8: ("uint8_t", 1), 16: ("uint16_t", 2), 32: ("uint32_t", 4),
              64: ("uint64_t", 8)}[W]
    mask_doc = (f"bit k < {W - 1}: test row k of the region (others hold on the leaf cell); "
                f"bit {W - 1}: test rows >= {W - 1}")
    ent_region, ent_mask, pair = _entry_tables(t.entry_region, t.entry_mask, ms)
    ert, ers = _index_type(ent_region)
    if pair is None:
        T.array(f"{s}_ent_region", ent_region, ert, ers, "candidate regions per leaf, ascending")
        T.array(f"{s}_ent_mask", ent_mask, mt, ms, mask_doc)
        entry = "e"
    else:
        pt_, ps_ = _index_type(pair)
        T.array(f"{s}_ent_pair", pair, pt_, ps_, "candidate per leaf entry (ascending regions): "
                "an index into the distinct (region, mask) pairs ent_region, ent_mask")
        T.array(f"{s}_ent_region", ent_region, ert, ers, "region of each distinct pair")
        T.array(f"{s}_ent_mask", ent_mask, mt, ms, mask_doc)
        entry = f"{s}_ent_pair[e]"
    R = len(law)
    m = law.G.shape[1]
    fn = f"pwactl_eval{suffix}"
    inp = p.inputs
    T.group = "frame, target, inputs"
    T.array(f"{s}_frame", np.concatenate([p.frame.centre, p.frame.scale]), comment=
            "point-location frame z = (x - centre) / scale: centre[N], scale[N]", double=True)
    T.array(f"{s}_target", np.hstack([p.target_A, p.target_b[:, None]]), double=True,
            comment=f"{p.target_b.size} target rows in z: a[0..N-1], b (a'z <= b)")
    T.array(f"{s}_ubox", np.concatenate([inp.lo, inp.hi]), double=True,
            comment="input bounds lo[M], hi[M] (+-DBL_MAX: none)")
    general, admissible, wdecl = input_projection_code(T, s, inp, m)
    code = f"""
/* ======== phase "{p.name}": {R} regions ======== */
{''.join(T.parts)}
static void {s}_to_z(const double x[PWACTL_N], double z[PWACTL_N])
{{
    int j;
    for (j = 0; j < PWACTL_N; ++j)
        z[j] = (x[j] - {s}_frame[j]) / {s}_frame[PWACTL_N + j];
}}

static double {s}_plane(unsigned long h, const double z[PWACTL_N])
{{
    const {scalar} *a = &{s}_hp[h * (PWACTL_N + 1)];
    double v = 0.0;
    int j;
    for (j = 0; j < PWACTL_N; ++j)
        v += (double)a[j] * z[j];
    return v - (double)a[PWACTL_N];
}}

/* 1 when region row q holds: s (a'z - b) <= PWACTL_TOL (NaN fails). */
static int {s}_row(unsigned long q, const double z[PWACTL_N])
{{
    unsigned long ref = {s}_reg_ref[q];
    double v = {s}_plane(ref >> 1, z);
    if (ref & 1u)
        v = -v;
    return v <= PWACTL_TOL;
}}

/* 1 when the rows of region r selected by mask hold: bit k < {W - 1} selects row k (visited by
 * its set bits), bit {W - 1} every row from {W - 1} on. */
static int {s}_hold(int r, {mt} mask, const double z[PWACTL_N])
{{
    unsigned long k, first = {s}_reg_off[r], count = {s}_reg_off[r + 1] - first;
    {mt} low = ({mt})(mask & ({mt})~(({mt})1 << {W - 1}));
    while (low) {{
        k = (unsigned long)PWACTL_CTZ(low);
        if (k >= count)
            break;  /* the sequential search's all-ones mask */
        low = ({mt})(low & (low - 1u));
        if (!{s}_row(first + k, z))
            return 0;
    }}
    if ((mask >> {W - 1}) & 1u)
        for (k = {W - 1}; k < count; ++k)
            if (!{s}_row(first + k, z))
                return 0;
    return 1;
}}
{general}
/* u = F[r] x + G[r]{", clipped to the region's bounds," if clip else ""} brought into the admissible inputs; r, or -1
 * when there is none (u untouched then). */
static int {s}_apply(int r, const double x[PWACTL_N], const double z[PWACTL_N], double u[PWACTL_M])
{{
    const {scalar} *F = &{s}_F[(unsigned long)r * PWACTL_M * PWACTL_N];
    double v[PWACTL_M]{wdecl};
    int i, j;
    (void)z;
    for (i = 0; i < PWACTL_M; ++i) {{
        double t = (double){s}_G[(unsigned long)r * PWACTL_M + i];
        for (j = 0; j < PWACTL_N; ++j)
            t += (double)F[i * PWACTL_N + j] * x[j];
        v[i] = t;
    }}
{clip}{admissible}    for (i = 0; i < PWACTL_M; ++i) {{
        double t = v[i];
        if (t < {s}_ubox[i])
            t = {s}_ubox[i];
        if (t > {s}_ubox[PWACTL_M + i])
            t = {s}_ubox[PWACTL_M + i];
        u[i] = t;
    }}
    return r;
}}

static int {s}_first_hit(const double z[PWACTL_N])
{{
    int r;
    for (r = 0; r < {R}; ++r)
        if ({s}_hold(r, ({mt})~({mt})0, z))
            return r;
    return -1;
}}

int {fn}_sequential(const double x[PWACTL_N], double u[PWACTL_M])
{{
    double z[PWACTL_N];
    int r;
    {s}_to_z(x, z);
    r = {s}_first_hit(z);
    return r < 0 ? -1 : {s}_apply(r, x, z, u);
}}

/* Leaf code (< 0) reached from code c, or 1 when z is in the band of a plane on the way. */
static long {s}_descend(long c, const double z[PWACTL_N])
{{
    while (c >= 0) {{
        double v = {s}_plane({s}_node_plane[c], z), w = (double){s}_node_band[c];
        if (v <= w && v >= -w)
            return 1;
        c = {s}_node_child[2 * c + (v > 0.0)];
    }}
    return c;
}}

static int {s}_in_box(const {scalar} *lo, const {scalar} *hi, const double z[PWACTL_N])
{{
    int j;
    for (j = 0; j < PWACTL_N; ++j)
        if (!(z[j] >= (double)lo[j] && z[j] <= (double)hi[j]))
            return 0;
    return 1;
}}

/* 1 when a hull row of group g proves that none of its regions holds z. */
static int {s}_outside_hull(unsigned long g, const double z[PWACTL_N])
{{
    unsigned long q;
    for (q = {s}_grp_hull_off[g]; q < {s}_grp_hull_off[g + 1]; ++q) {{
        unsigned long ref = {s}_grp_hull_ref[q];
        double v = {s}_plane(ref >> 1, z);
        if (ref & 1u)
            v = -v;
        if (v > (double){s}_grp_hull_ext[q])
            return 1;
    }}
    return 0;
}}

/* The region the tree finds for z (as {s}_first_hit), or -1. */
static int {s}_tree(const double z[PWACTL_N])
{{
    long c, leaf;
    unsigned long k, e, last;
    if ({R} == 0 || !{s}_in_box(&{s}_box[0], &{s}_box[PWACTL_N], z))
        return -1;
    c = {s}_descend({int(t.root)}, z);
    if (c > 0)
        return {s}_first_hit(z);
    c = -c - 1;
    for (k = {s}_gleaf_off[c]; k < {s}_gleaf_off[c + 1]; ++k) {{
        unsigned long g = {s}_gleaf_grp[k];
        if (!{s}_in_box(&{s}_grp_box[2 * PWACTL_N * g], &{s}_grp_box[2 * PWACTL_N * g + PWACTL_N], z)
            || {s}_outside_hull(g, z))
            continue;
        leaf = {s}_descend({s}_grp_root[g], z);
        if (leaf > 0)
            return {s}_first_hit(z);
        leaf = -leaf - 1;
        last = {s}_leaf_off[leaf + 1];
        for (e = {s}_leaf_off[leaf]; e < last; ++e)
            if ({s}_hold((int){s}_ent_region[{entry}], {s}_ent_mask[{entry}], z))
                return (int){s}_ent_region[{entry}];
    }}
    return -1;
}}

int {fn}(const double x[PWACTL_N], double u[PWACTL_M])
{{
    double z[PWACTL_N];
    int r;
    {s}_to_z(x, z);
    r = {s}_tree(z);
    return r < 0 ? -1 : {s}_apply(r, x, z, u);
}}

int pwactl_layer{suffix}(int region)
{{
    return (region >= 0 && region < {R}) ? (int){s}_layer[region] : -1;
}}

int pwactl_in_target{suffix}(const double x[PWACTL_N])
{{
    double z[PWACTL_N];
    int i, j;
    {s}_to_z(x, z);
    for (i = 0; i < {p.target_b.size}; ++i) {{
        double v = 0.0;
        for (j = 0; j < PWACTL_N; ++j)
            v += {s}_target[i * (PWACTL_N + 1) + j] * z[j];
        if (!(v <= {s}_target[i * (PWACTL_N + 1) + PWACTL_N] + PWACTL_TOL))
            return 0;
    }}
    return {1 if p.target_b.size else 0};
}}

int pwactl_state_layer{suffix}(const double x[PWACTL_N], int region)
{{
    return pwactl_in_target{suffix}(x) ? 0 : pwactl_layer{suffix}(region);
}}
"""
    assert m >= 1
    return code, T.bytes, dict(T.bytes_by_group)


def _split_by_side(bounds, keep):
    """``(order, split)``: the bounds with ``keep`` set, lower first per region, and the
    ``2R+1`` offsets of each region's lower and upper runs in ``order``."""
    R = len(bounds)
    off, side = np.asarray(bounds.offsets, dtype=np.int64), np.asarray(bounds.side)
    order, split = [], np.zeros(2 * R + 1, dtype=np.int64)
    for r in range(R):
        rows = np.arange(off[r], off[r + 1])
        rows = rows[keep[rows]]
        split[2 * r] = len(order)
        order.extend(rows[side[rows] < 0])
        split[2 * r + 1] = len(order)
        order.extend(rows[side[rows] > 0])
    split[2 * R] = len(order)
    return np.array(order, dtype=np.int64), split


def _bounds_code(T, s, bounds, n, refs=None, row_codes=None, mode=None):
    """Tables (appended to ``T``) and statements of a clipped law's bounds: on region ``r``
    ``v[0]`` becomes ``clip(v, max lower, min upper)`` (:func:`pwactl.law.table.clip_to_bounds`).

    A bound that ``refs`` (:class:`pwactl.export.bound_refs.BoundReferences`) references is
    computed from its successor's row in the hyperplane table (``row_codes``: each stacked
    region row's ``2 h + flip``) under the region's mode; the others are stored rows
    ``F_b, G_b``."""
    if T.m != 1:
        raise ValueError(f"a clipped law has one input; this one has {T.m}")
    K = len(bounds.side)
    referenced = np.zeros(K, dtype=bool) if refs is None else refs.row >= 0
    order, split = _split_by_side(bounds, ~referenced)
    rows = (np.hstack([bounds.F[order], bounds.G[order, None]]) if order.size
            else np.zeros((0, n + 1)))
    # always double, also with --float32: the rows u <= (b - a'(A x + f)) / a'B of successor
    # facets nearly parallel to B have coefficients ~1e8 that cancel (pwactl.export.float32)
    T.array(f"{s}_bnd", rows, double=True, comment=f"{order.size} input bound rows (user units): "
            "F_b[0..N-1], G_b; value F_b x + G_b")
    bt, bs = _index_type(split)
    T.array(f"{s}_bnd_off", split, bt, bs, "region r: lower bounds (u >= value) "
            "bnd_off[2r] .. bnd_off[2r+1]-1, upper (u <= value) .. bnd_off[2r+2]-1")
    explicit = f"""        for (k = {s}_bnd_off[2 * r]; k < {s}_bnd_off[2 * r + 2]; ++k) {{
            const double *a = &{s}_bnd[k * (PWACTL_N + 1)];
            double t = a[PWACTL_N];
            for (j = 0; j < PWACTL_N; ++j)
                t += a[j] * x[j];
            if (k < {s}_bnd_off[2 * r + 1]) {{
                if (t > lo)
                    lo = t;
            }} else if (t < hi)
                hi = t;
        }}
"""
    by_ref = ""
    if referenced.any():
        rorder, rsplit = _split_by_side(bounds, referenced)
        codes = row_codes[refs.row[rorder]]
        ct, cs = _index_type(codes)
        T.array(f"{s}_bref", codes, ct, cs, f"{rorder.size} input bounds by reference: 2*h + flip "
                "of the successor row s (a'z+ - b) <= -mu (hyperplane h of the table above)")
        rt, rs = _index_type(rsplit)
        T.array(f"{s}_bref_off", rsplit, rt, rs, "region r: lower bounds bref_off[2r] .. "
                "bref_off[2r+1]-1, upper .. bref_off[2r+2]-1")
        T.array(f"{s}_bref_mu", refs.offset, double=True, comment="region r: offset mu of its "
                "successor rows")
        T.array(f"{s}_bref_inv", refs.inv[rorder], comment="per bound by reference: 1 / (s a'B) "
                "of its row under the region's mode")
        modes = sorted(refs.dynamics)
        dyn = np.concatenate([np.concatenate([refs.dynamics[i][0].reshape(-1), refs.dynamics[i][1],
                                              refs.dynamics[i][2]]) for i in modes])
        T.array(f"{s}_dyn", dyn, double=True, comment="scaled dynamics z+ = A z + B w + f of "
                "each mode: A[N*N] row-major, B[N] (unused: bref_inv holds 1 / a'B), f[N]")
        slot = {i: k for k, i in enumerate(modes)}
        mode_slot = np.array([slot.get(int(i), 0) for i in np.asarray(mode)],
                             dtype=np.int64)
        mt, ms = _index_type(mode_slot)
        T.array(f"{s}_dyn_of", mode_slot, mt, ms, "region r: its mode's entry in dyn")
        T.array(f"{s}_win", [refs.cu, refs.su], double=True, comment="u = cu + su w")
        by_ref = f"""        if ({s}_bref_off[2 * r] < {s}_bref_off[2 * r + 2]) {{
            const double *D = &{s}_dyn[(unsigned long){s}_dyn_of[r] * (PWACTL_N * PWACTL_N + 2 * PWACTL_N)];
            double y[PWACTL_N], mu = {s}_bref_mu[r];
            for (i = 0; i < PWACTL_N; ++i) {{  /* y = A z + f */
                y[i] = D[PWACTL_N * PWACTL_N + PWACTL_N + i];
                for (j = 0; j < PWACTL_N; ++j)
                    y[i] += D[i * PWACTL_N + j] * z[j];
            }}
            for (k = {s}_bref_off[2 * r]; k < {s}_bref_off[2 * r + 2]; ++k) {{
                unsigned long ref = {s}_bref[k];
                const {T.scalar} *a = &{s}_hp[(ref >> 1) * (PWACTL_N + 1)];
                double sg = (ref & 1u) ? -1.0 : 1.0, num = sg * (double)a[PWACTL_N] - mu, t;
                for (j = 0; j < PWACTL_N; ++j)
                    num -= sg * (double)a[j] * y[j];
                t = {s}_win[0] + {s}_win[1] * (num * (double){s}_bref_inv[k]);
                if (k < {s}_bref_off[2 * r + 1]) {{
                    if (t > lo)
                        lo = t;
                }} else if (t < hi)
                    hi = t;
            }}
        }}
"""
    return f"""    {{  /* the clipped law: u = clip(F x + G, max lower, min upper) */
        unsigned long k;
        double lo = -{_DBL_MAX!r}, hi = {_DBL_MAX!r};
{explicit}{by_ref}        if (v[0] < lo)
            v[0] = lo;
        if (v[0] > hi)
            v[0] = hi;
    }}
"""


#: Index of the lowest set bit of a non-zero mask: the compiler's instruction where it has
#: one, else a loop (C99 has no such function).
_CTZ = """
#if defined(__GNUC__) || defined(__clang__)
#define PWACTL_CTZ(v) __builtin_ctzll((unsigned long long)(v))
#else
static int pwactl_ctz(unsigned long long v)
{
    int k = 0;
    while (!(v & 1u)) {
        v >>= 1;
        ++k;
    }
    return k;
}
#define PWACTL_CTZ(v) pwactl_ctz((unsigned long long)(v))
#endif
"""


def generate_c(phases, spec_hash="", header_name="pwactl_controller", state_names=None,
               input_names=None, version="", suffixed=None):
    """C header and source text for ``phases`` (a list of :class:`PhaseExport`).

    Parameters
    ----------
    phases : list of PhaseExport
        All of one problem (same state and input dimension).
    suffixed : bool, optional
        Suffix the function names with the phase name; default: when more
        than one phase is exported.

    Returns
    -------
    header, source : str
    table_bytes : dict
        Bytes of the static tables per phase name.
    table_parts : dict
        Per phase name, those bytes by part: ``location`` (hyperplanes, region rows, tree),
        ``law`` (``F``, ``G``, layers), ``bounds`` (a clipped law's bound rows),
        ``frame, target, inputs`` (always double).
    """
    if not phases:
        raise ValueError("nothing to export: no phase")
    n = phases[0].tree.dim
    m = phases[0].law.G.shape[1]
    if any(p.tree.dim != n or p.law.G.shape[1] != m for p in phases):
        raise ValueError("all exported phases must have the same state and input dimension")
    suffixed = len(phases) > 1 if suffixed is None else suffixed
    symbols = [p.symbol for p in phases]
    if len(set(symbols)) != len(symbols):
        twins = sorted({p.name for p in phases if symbols.count(p.symbol) > 1})
        raise PwactlError(f"phases {', '.join(map(repr, twins))} give the same C name "
                          f"({', '.join(sorted({c_identifier(t) for t in twins}))}); rename one, "
                          "or export one phase at a time with --phase")
    f32 = phases[0].float32
    scalar = "float" if f32 else "double"
    guard = c_identifier(header_name).upper() + "_H"
    codes, table_bytes, table_parts, summary, protos = [], {}, {}, [], []
    generated = [_phase_code(p, "_" + p.symbol if suffixed else "", scalar) for p in phases]
    if _doubly_defined("".join(g[0] for g in generated)):
        # a phase name that makes one table's name another's or a function's (phases "a"
        # and "a_grp": a_grp_box; phase "pwactl": pwactl_layer): indexed internal names
        generated = [_phase_code(replace(p, symbol=f"pwactl_p{k}"),
                                 "_" + p.symbol if suffixed else "", scalar)
                     for k, p in enumerate(phases)]
    for p, (code, nbytes, parts) in zip(phases, generated):
        suffix = "_" + p.symbol if suffixed else ""
        codes.append(code)
        table_bytes[p.name] = nbytes
        table_parts[p.name] = parts
        st = p.tree.stats()
        summary.append(
            f" * phase \"{p.name}\": pwactl_eval{suffix}: {st.regions} regions, "
            f"{int(p.tree.pool.refs.size)} region rows,\n"
            f" *   {st.hyperplanes} distinct hyperplanes; tree: {st.nodes} nodes, {st.leaves} leaves, "
            f"depth {st.depth},\n"
            f" *   hyperplane evaluations per call: worst {st.worst_evaluations}, mean over leaves "
            f"{st.mean_evaluations:.1f} (+ {2 * n} box comparisons);\n"
            f" *   a state in a band: sequential search, at most {st.band_fallback_rows} rows;\n"
            + (f" *   clipped law: {int(p.law.bounds.offsets[-1])} input bound rows, "
               f"{0 if p.bound_refs is None else p.bound_refs.count} of them computed from "
               "successor rows;\n"
               if p.law.bounds is not None else "")
            + f" *   static tables {nbytes} bytes ("
            + ", ".join(f"{k} {v}" for k, v in parts.items()) + ").")
        protos.append(f"int pwactl_eval{suffix}(const double x[PWACTL_N], double u[PWACTL_M]);\n"
                      f"int pwactl_eval{suffix}_sequential(const double x[PWACTL_N], "
                      f"double u[PWACTL_M]);\n"
                      f"int pwactl_layer{suffix}(int region);\n"
                      f"int pwactl_in_target{suffix}(const double x[PWACTL_N]);\n"
                      f"int pwactl_state_layer{suffix}(const double x[PWACTL_N], int region);\n")
    names = ""
    if state_names:
        names += f" * x = ({', '.join(state_names)})\n"
    if input_names:
        names += f" * u = ({', '.join(input_names)})\n"
    if f32:
        prec = (" * Tables are float (--float32), arithmetic is double.  This is exactly the\n"
                " * controller of the law with every table entry rounded to float32: a row test\n"
                f" * a'x - b moves by at most 2^-24 (|x|_2 + |b|) = {FLOAT32_UNIT:.3g} (|x|_2 + |b|), and\n"
                " * |u_i - u_i(double)| <= (2^-24 + (N+2) 2^-53) (sum_j |F_ij x_j| + |G_i|); a clipped\n"
                " * law's stored bound rows stay double (error (N+2) 2^-53 (|F_b| |x| + |G_b|) each),\n"
                " * its bounds by reference are computed from the rounded successor rows\n"
                " * (pwactl.export.bound_refs; pwactl verify --float32 proves this law).\n")
        for p in phases:
            if p.gain_shift is not None and np.any(p.gain_shift > 0):
                prec += (f" * Phase \"{p.name}\": plus |dG_i| <= "
                         + ", ".join(f"{v:.3g}" for v in p.gain_shift)
                         + ": rounding put u = F x + G of some regions outside an input\n"
                         " * row where the law saturates, and their G was moved back inside\n"
                         " * (pwactl.export.float32.gains_inside_inputs).\n")
    else:
        prec = " * Tables and arithmetic are double.\n"
    head = (f"/* {header_name} -- explicit minimum-time controller exported by pwactl {version}.\n"
            f" * Generated file: do not edit.  C99, no dependencies beyond <stdint.h>,\n"
            f" * no dynamic allocation, no mutable state (re-entrant).\n"
            f" *\n * spec hash: {spec_hash or '(unknown)'}\n"
            f" * N = {n} states, M = {m} inputs\n{names}"
            + "\n".join(summary) + "\n *\n"
            " * pwactl_eval*(x, u): region index (regions in ascending layer order, as in the\n"
            " * result file; where regions of different layers overlap the lowest layer wins)\n"
            " * or -1 when x is outside the controllable set (or has a NaN component, or no\n"
            " * admissible input exists at x).  u is written only when the result is >= 0; on -1\n"
            " * u is untouched.  u is the region's law F[r] x + G[r] where it satisfies the input\n"
            " * constraints (for a clipped law, F[r] x + G[r] clipped to the largest lower and the\n"
            " * smallest upper of region r's bounds first: stored rows F_b x + G_b, and bounds\n"
            " * by reference w <> (s b - mu - s a'(A z + f)) / (s a'B), u = cu + su w, from a\n"
            " * successor row s (a'z - b) <= 0 of the hyperplane table under the region's mode),\n"
            " * else its projection\n"
            " * onto the admissible inputs at x (clipped to the\n"
            " * bounds for box inputs; exact active-set projection in the scaled inputs\n"
            " * w = (u - cu) / su where mixed rows couple x and u): never outside them.\n"
            " * *_sequential: the same by first-hit search over all regions (reference).\n"
            " * pwactl_layer*(r): the layer (steps to the target, >= 1) of region r, -1 for r < 0.\n"
            " * pwactl_in_target*(x): 1 when x is in the phase's target (within PWACTL_TOL).\n"
            " * pwactl_state_layer*(x, r): steps to the target from x, r the result of\n"
            " * pwactl_eval*(x, u): 0 when x is in the target (whether r >= 0 or -1; u is the\n"
            " * law's input when r >= 0, untouched when r = -1), else pwactl_layer*(r).\n"
            " * Coordinates: containment is tested in the problem's scaled coordinates\n"
            " * z = (x - centre) / scale (tables *_frame; every state axis of the phases' X\n"
            " * box mapped to [-1, 1]), where the tables' rows are unit-norm: x is in region r\n"
            f" * when every row has a'z - b <= PWACTL_TOL = {CONTAIN_TOL!r}, a distance in scaled\n"
            " * units (pwactl.geometry.tolerances.CONTAIN_TOL).  The tree returns exactly what\n"
            " * the sequential search returns: a state within a node's band of its hyperplane\n"
            " * (node_band) is handed to the sequential search.\n" + prec + " */\n")
    header = (head + f"#ifndef {guard}\n#define {guard}\n\n"
              f"#define PWACTL_N {n}\n#define PWACTL_M {m}\n\n"
              "#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n" + "".join(protos)
              + "\n#ifdef __cplusplus\n}\n#endif\n\n#endif\n")
    source = (head + f"#include <stdint.h>\n#include \"{header_name}.h\"\n\n"
              f"#define PWACTL_TOL {CONTAIN_TOL!r}\n#define PWACTL_FEAS_TOL {FEAS_TOL!r}\n"
              + _CTZ + "".join(codes))
    return header, source, table_bytes, table_parts
