"""C code of the admissible-input projection of an exported phase (:mod:`pwactl.locate.inputs`).

Only phases whose input rows are not all bounds on one input get it: the law's
input is tested against every input row in the scaled coordinates ``(z, w)`` and,
where one fails, replaced by the first candidate active set's point that passes
(the tables are ``AdmissibleInputs.rows_*``, ``subsets`` and ``ginv``, tried in the
same order as in Python).  The bounds are clipped to afterwards in every phase.
"""

from __future__ import annotations

import numpy as np

__all__ = ["input_projection_code"]


def input_projection_code(T, s, inp, m):
    """``(functions, statements, declarations)`` of the projection for phase symbol ``s``
    (tables appended to ``T``, a ``c_code._Tables``); three empty strings when ``inp`` has
    bounds only."""
    general = ""
    if inp.general:
        P, S = inp.rows_b.size, len(inp.subsets)
        T.array(f"{s}_irow", np.hstack([inp.rows_z, inp.rows_w, inp.rows_b[:, None]]), double=True,
                comment=f"{P} input rows in (z, w): az[N], aw[M], b (az'z + aw'w <= b)")
        T.array(f"{s}_uscale", np.concatenate([inp.cu, inp.su]), double=True,
                comment="scaled inputs w = (u - cu) / su: cu[M], su[M]")
        T.array(f"{s}_sub_k", [len(q) for q in inp.subsets], "int32_t", 4,
                "candidate active sets, tried in order: size")
        idx = np.full((S, m), 0, dtype=np.int64)
        for q, sub in enumerate(inp.subsets):
            idx[q, :len(sub)] = sub
        T.array(f"{s}_sub_idx", idx, "int32_t", 4, "rows of each set (M slots)")
        T.array(f"{s}_sub_ginv", inp.ginv, double=True,
                comment="inverse Gram matrix of each set's aw rows (M x M, zero-padded)")
        general = f"""
/* The projection of w onto {{w : aw'w <= b - az'z}} (exact: the first candidate active set whose
 * multipliers are >= -PWACTL_FEAS_TOL and whose point satisfies every row within it); 0 when the
 * set is empty. */
static int {s}_project(const double z[PWACTL_N], double w[PWACTL_M])
{{
    double beta[{P}], r[PWACTL_M], lam[PWACTL_M], c[PWACTL_M];
    int i, j, a, q, k, ok;
    for (i = 0; i < {P}; ++i) {{
        const double *row = &{s}_irow[i * (PWACTL_N + PWACTL_M + 1)];
        double v = row[PWACTL_N + PWACTL_M];
        for (j = 0; j < PWACTL_N; ++j)
            v -= row[j] * z[j];
        beta[i] = v;
    }}
    for (q = 0; q < {S}; ++q) {{
        k = {s}_sub_k[q];
        for (a = 0; a < k; ++a) {{
            const double *row = &{s}_irow[{s}_sub_idx[q * PWACTL_M + a] * (PWACTL_N + PWACTL_M + 1)];
            double v = 0.0;
            for (j = 0; j < PWACTL_M; ++j)
                v += row[PWACTL_N + j] * w[j];
            r[a] = v - beta[{s}_sub_idx[q * PWACTL_M + a]];
        }}
        ok = 1;
        for (a = 0; a < k && ok; ++a) {{
            double v = 0.0;
            for (i = 0; i < k; ++i)
                v += r[i] * {s}_sub_ginv[(q * PWACTL_M + a) * PWACTL_M + i];
            lam[a] = v;
            ok = v >= -PWACTL_FEAS_TOL;
        }}
        if (!ok)
            continue;
        for (j = 0; j < PWACTL_M; ++j) {{
            double v = w[j];
            for (a = 0; a < k; ++a)
                v -= lam[a] * {s}_irow[{s}_sub_idx[q * PWACTL_M + a] * (PWACTL_N + PWACTL_M + 1)
                                      + PWACTL_N + j];
            c[j] = v;
        }}
        for (i = 0; i < {P} && ok; ++i) {{
            const double *row = &{s}_irow[i * (PWACTL_N + PWACTL_M + 1)];
            double v = 0.0;
            for (j = 0; j < PWACTL_M; ++j)
                v += row[PWACTL_N + j] * c[j];
            ok = v - beta[i] <= PWACTL_FEAS_TOL;
        }}
        if (ok) {{
            for (j = 0; j < PWACTL_M; ++j)
                w[j] = c[j];
            return 1;
        }}
    }}
    return 0;
}}

/* 1 when some input row fails at (z, u): the law's input is then projected. */
static int {s}_violated(const double z[PWACTL_N], const double u[PWACTL_M], double w[PWACTL_M])
{{
    int i, j, bad = 0;
    for (j = 0; j < PWACTL_M; ++j)
        w[j] = (u[j] - {s}_uscale[j]) / {s}_uscale[PWACTL_M + j];
    for (i = 0; i < {P} && !bad; ++i) {{
        const double *row = &{s}_irow[i * (PWACTL_N + PWACTL_M + 1)];
        double v = 0.0, t = 0.0;
        for (j = 0; j < PWACTL_M; ++j)
            v += row[PWACTL_N + j] * w[j];
        for (j = 0; j < PWACTL_N; ++j)
            t += row[j] * z[j];
        bad = v - (row[PWACTL_N + PWACTL_M] - t) > 0.0;
    }}
    return bad;
}}
"""
        admissible = f"""    if ({s}_violated(z, v, w)) {{
        if (!{s}_project(z, w))
            return -1;
        for (i = 0; i < PWACTL_M; ++i)
            v[i] = {s}_uscale[i] + {s}_uscale[PWACTL_M + i] * w[i];
    }}
"""
        wdecl = ", w[PWACTL_M]"
    else:
        admissible, wdecl = "", ""
    return general, admissible, wdecl
