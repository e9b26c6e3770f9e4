"""Read a pwactl result file back into pwactl's objects.

The only module that reads result files.  Everything is rebuilt from the
file alone — the spec file named in it is never opened.  Files that are not
pwactl results, of another major schema version, truncated or otherwise
damaged are refused with one :class:`~pwactl.errors.ResultFileError`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from pwactl.errors import ResultFileError
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.table import InputBounds, PiecewiseAffineLaw
from pwactl.model import (Cost, CoverSet, Mode, Phase, Problem, Simulation, StopRules, Uncertainty,
                          SynthesisOptions)
from pwactl.store.schema import (FORMAT_MARKER, READABLE_MAJORS, SCHEMA_VERSION, STEP_ATTRIBUTE, STEP_FIELDS,
                                 decode_str, decode_str_array, major_of)

__all__ = ["StoredResult", "read_result", "open_result"]


@dataclass(frozen=True, eq=False)
class StoredResult:
    """Everything a result file holds.

    Attributes
    ----------
    problem : Problem
        Rebuilt from ``/model`` and ``/spec``.
    layers : dict of str to PhaseLayers
        Per phase name, in file order.
    laws : dict of str to PiecewiseAffineLaw
        Phases that have a law.
    law_geometry : dict of str to dict
        Per phase: ``chebyshev_centre``, ``chebyshev_radius``, ``bbox_lo``, ``bbox_hi``.
    checks : dict or None
        ``{check name: result}`` as written by :func:`pwactl.store.writer.write_checks`;
        None when no checks were stored.
    attrs : dict
        Root attributes: ``schema_version``, ``pwactl_version``, ``spec_hash``, ``created``.
    path : str
    """

    problem: Problem
    layers: dict
    laws: dict
    law_geometry: dict
    checks: dict | None
    attrs: dict
    path: str


def open_result(path) -> h5py.File:
    """Open ``path`` read-only after checking it is a pwactl result of a known major schema.

    Raises
    ------
    ResultFileError
        Missing, unreadable, truncated, not a pwactl result, or an unknown major schema.
    """
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"{path}: no such result file")
    try:
        h = h5py.File(path, "r")
    except OSError as exc:
        detail = str(exc)
        if "truncated" in detail:
            raise ResultFileError(f"{path}: truncated HDF5 file (incomplete copy or killed writer)") \
                from None
        raise ResultFileError(f"{path}: not an HDF5 file (not a pwactl result)") from None
    try:
        marker = decode_str(h.attrs.get("format", b""))
        if marker != FORMAT_MARKER:
            raise ResultFileError(f"{path}: not a pwactl result file (root attribute 'format' is "
                                  f"{marker!r}, expected {FORMAT_MARKER!r})")
        version = decode_str(h.attrs.get("schema_version", b""))
        try:
            major = major_of(version)
        except ValueError:
            raise ResultFileError(f"{path}: malformed schema_version {version!r}") from None
        if major not in READABLE_MAJORS:
            reads = ", ".join(f"{v}.x" for v in READABLE_MAJORS)
            raise ResultFileError(f"{path}: schema version {version} is not supported by this pwactl "
                                  f"(reads {reads})")
    except ResultFileError:
        h.close()
        raise
    except Exception as exc:  # damaged metadata
        h.close()
        raise ResultFileError(f"{path}: damaged result file ({exc})") from None
    return h


# -- helpers ----------------------------------------------------------------------------------
def _arr(g, name, dtype=np.float64):
    return np.array(g[name][()], dtype=dtype)


def _poly(g, prefix):
    return Polytope(_arr(g, f"{prefix}_A"), _arr(g, f"{prefix}_b"), normalise=False)


def _opt_attr(g, key, kind):
    """Attribute ``key`` converted to ``kind`` (int, float or str); None when absent."""
    if key not in g.attrs:
        return None
    value = g.attrs[key]
    if kind is str:
        return decode_str(value)
    return kind(value)


def _opt_arr(g, key):
    return _arr(g, key) if key in g else None


def _json(g, name):
    return json.loads(decode_str(g[name][()]))


def _stack(g):
    return PolytopeStack(_arr(g, "rows"), _arr(g, "b"), _arr(g, "offsets", np.int64))


# -- the problem ------------------------------------------------------------------------------
def _read_phase_def(pg):
    st = pg["stop"]
    kind = decode_str(st.attrs["until_covers"])
    cover = None
    if kind == "points":
        cover = CoverSet(points=_arr(st, "cover_points"))
    elif kind == "box":
        cover = CoverSet(box=_poly(st, "cover_box"))
    elif kind == "phase":
        cover = CoverSet(phase=decode_str(st.attrs["cover_phase"]))
    elif kind in ("set", "hull"):
        cover = CoverSet(polytope=_poly(st, "cover_set"),
                         hull_points=_arr(st, "cover_hull_points") if kind == "hull" else None)
    stop = StopRules(max_steps=_opt_attr(st, "max_steps", int),
                     max_regions=_opt_attr(st, "max_regions", int),
                     time_limit=_opt_attr(st, "time_limit", float),
                     until_converged=bool(st.attrs["until_converged"]), until_covers=cover)
    cg = pg["cost"]
    cost = Cost(*(_arr(cg, k) for k in ("Q", "R", "P", "x_ref", "u_ref")))
    hands = _opt_attr(pg, "hands_over_to", str)
    synthesis = SynthesisOptions()  # files without the group: the defaults
    if "synthesis" in pg:
        yg = pg["synthesis"]
        synthesis = SynthesisOptions(float(yg.attrs["sliver_ratio"]),
                                     _opt_attr(yg, "max_rows", int), float(yg.attrs["margin"]),
                                     _opt_attr(yg, "law", str) or "regions",
                                     _opt_attr(yg, "approx_depth", float),
                                     _opt_attr(yg, "row_growth", float) or 3.0,
                                     _opt_attr(yg, "exact_steps", int) or 0)
    return Phase(name=decode_str(pg.attrs["name"]), modes=decode_str_array(pg["modes"][()]),
                 constraints=_poly(pg, "constraints"), X=_poly(pg, "X"), U=_poly(pg, "U"),
                 target=_poly(pg, "target"), cost=cost, stop=stop, hands_over_to=hands,
                 synthesis=synthesis,
                 uncertainty=_read_uncertainty(pg["uncertainty"]) if "uncertainty" in pg
                 else None)


def _read_uncertainty(ug):
    names = decode_str_array(ug["parameter_names"][()])
    lo, hi = _arr(ug, "parameter_lo"), _arr(ug, "parameter_hi")
    vg = ug["vertex_models"]
    vertex = tuple(tuple(zip(_arr(vg[k], "A"), _arr(vg[k], "B"), _arr(vg[k], "f")))
                   for k in sorted(vg))
    levels = tuple(zip(_arr(ug, "gap_levels_points_per_axis", np.int64).tolist(),
                       _arr(ug, "gap_levels_lo"), _arr(ug, "gap_levels_hi")))
    return Uncertainty(parameters={k: (float(a), float(b)) for k, a, b in zip(names, lo, hi)},
                       disturbance_lo=_arr(ug, "disturbance_lo"),
                       disturbance_hi=_arr(ug, "disturbance_hi"), vertex_models=vertex,
                       gap_lo=_arr(ug, "gap_lo"), gap_hi=_arr(ug, "gap_hi"), gap_levels=levels)


def _read_simulation(sg):
    return Simulation(x0=_arr(sg, "x0"), t_end=float(sg.attrs["t_end"]),
                      setpoints=_json(sg, "setpoints"), lq_Q=_opt_arr(sg, "lq_Q"),
                      lq_R=_opt_arr(sg, "lq_R"), lq_Qi=_opt_attr(sg, "lq_Qi", float),
                      options=_json(sg, "options"), u0=_opt_arr(sg, "u0"),
                      initial_condition=_opt_attr(sg, "initial_condition", str),
                      initial_mode=_opt_attr(sg, "initial_mode", str),
                      lq_mode=_opt_attr(sg, "lq_mode", str))


def _read_problem(h):
    g = h["model"]
    modes = []
    for key in sorted(g["modes"]):
        mg = g["modes"][key]
        cont = {k: _opt_arr(mg, k) for k in ("Ac", "Bc", "fc")}
        modes.append(Mode(name=decode_str(mg.attrs["name"]), A=_arr(mg, "A"), B=_arr(mg, "B"),
                          f=_arr(mg, "f"),
                          domain=Polytope(_arr(mg, "domain_H"), _arr(mg, "domain_K"),
                                          normalise=False), **cont))
    phases = tuple(_read_phase_def(g["phases"][k]) for k in sorted(g["phases"]))
    names = decode_str_array(g["parameter_names"][()])
    values = _arr(g, "parameter_values")
    sim = _read_simulation(g["simulation"]) if "simulation" in g else None
    n, m = len(g["states"][()]), len(g["inputs"][()])
    delay = _opt_attr(g, "input_delay", int) or 0
    if delay < 0 or m * delay >= n:
        raise ValueError(f"model input_delay {delay} does not fit {n} states and {m} inputs")
    return Problem(name=decode_str(g.attrs["name"]), states=decode_str_array(g["states"][()]),
                   inputs=decode_str_array(g["inputs"][()]), units=_json(g, "units"),
                   Ts=float(g.attrs["Ts"]), modes=tuple(modes), phases=phases,
                   parameters={k: float(v) for k, v in zip(names, values)}, simulation=sim,
                   spec_text=decode_str(h["spec"]["text"][()]),
                   spec_hash=decode_str(h["spec"].attrs["spec_hash"]),
                   source=decode_str(g.attrs["source"]),
                   discretization=decode_str(g.attrs["discretization"]),
                   description=decode_str(g.attrs["description"]),
                   input_delay=delay)


# -- per phase --------------------------------------------------------------------------------
def _read_layers(g, name, diagnostics_table, stop_reason, handover):
    from pwactl.results import PhaseLayers, Piece, StepRow

    lg = g["layers"]
    stack = _stack(lg)
    layer = _arr(lg, "layer", np.int64)
    mode = _arr(lg, "mode", np.int64)
    succ = _arr(lg, "successor", np.int64)
    loff = _arr(lg, "layer_offsets", np.int64)
    layers = tuple(tuple(Piece(polytope=stack[k], layer=int(layer[k]), mode=int(mode[k]),
                               successor=int(succ[k])) for k in range(loff[j], loff[j + 1]))
                   for j in range(loff.size - 1))
    rows = []
    for rec in diagnostics_table:
        values = {k: rec[k] for k in STEP_FIELDS}
        values["volume_method"] = bytes(values["volume_method"]).decode("utf-8")
        values["volume_fraction"] = float(values["volume_fraction"])
        values["seconds"] = float(values["seconds"])
        for k in STEP_FIELDS:
            if k not in ("volume_method", "volume_fraction", "seconds"):
                values[k] = int(values[k])
        rows.append(StepRow(**{STEP_ATTRIBUTE.get(k, k): v for k, v in values.items()}))
    return PhaseLayers(phase=name, layers=layers, diagnostics=tuple(rows), stop_reason=stop_reason,
                       handover=handover)


def _read_law(g, name):
    lg = g["law"]
    law = PiecewiseAffineLaw(phase=name, regions=_stack(lg), F=_arr(lg, "F"), G=_arr(lg, "G"),
                             layer=_arr(lg, "layer", np.int64), mode=_arr(lg, "mode", np.int64),
                             piece=_arr(lg, "piece", np.int64),
                             successor=_arr(lg, "successor", np.int64),
                             bounds=_read_bounds(lg))
    geo = {k: _arr(lg, k) for k in ("chebyshev_centre", "chebyshev_radius", "bbox_lo", "bbox_hi")}
    _check_law(law, geo)
    return law, geo


def _check_law(law, geo):
    """Shapes that agree and finite numbers where the law is evaluated: a file that fails
    is refused, not evaluated into NaN inputs or exported (``verify`` proves the rest)."""
    st = law.regions
    R, n = st.offsets.size - 1, st.rows.shape[1]
    m = law.G.shape[1] if law.G.ndim == 2 else -1
    if law.F.shape != (R, m, n) or law.G.shape != (R, m) or m < 1:
        raise ValueError(f"law/F {law.F.shape} and law/G {law.G.shape} do not fit {R} regions "
                         f"of {n} states")
    for key in ("layer", "mode", "piece", "successor"):
        if getattr(law, key).shape != (R,):
            raise ValueError(f"law/{key} has shape {getattr(law, key).shape}, not ({R},)")
    if R and (law.layer.min() < 1 or law.mode.min() < 0):
        raise ValueError("law/layer or law/mode out of range")
    for key, shape in (("bbox_lo", (R, n)), ("bbox_hi", (R, n)), ("chebyshev_centre", (R, n)),
                       ("chebyshev_radius", (R,))):
        if geo[key].shape != shape:
            raise ValueError(f"law/{key} has shape {geo[key].shape}, not {shape}")
    arrays = {"law/rows": st.rows, "law/b": st.b, "law/F": law.F, "law/G": law.G}
    if law.bounds is not None:
        arrays.update({"law/bound_F": law.bounds.F, "law/bound_G": law.bounds.G})
    for key, a in arrays.items():
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{key} holds non-finite numbers")


def _read_bounds(lg):
    """A clipped law's input bounds (schema 2.0), None for a region law."""
    if "bound_offsets" not in lg:
        return None
    bounds = InputBounds(F=_arr(lg, "bound_F"), G=_arr(lg, "bound_G"),
                         side=_arr(lg, "bound_side", np.int8),
                         offsets=_arr(lg, "bound_offsets", np.int64))
    K, R = len(bounds.side), len(lg["offsets"]) - 1
    off = bounds.offsets
    if (len(off) != R + 1 or off[0] != 0 or off[-1] != K or np.any(np.diff(off) < 0)
            or bounds.F.shape[0] != K or bounds.G.shape != (K,)
            or not np.all(np.isin(bounds.side, (-1, 1)))):
        raise ValueError("law/bound_*: inconsistent shapes or offsets")
    return bounds


def _read_handover(g):
    hg = g["handover"]
    if not int(hg.attrs["present"]):
        return None
    witness = _opt_arr(hg, "witness")
    return {"next": _opt_attr(hg, "next", str), "holds": bool(hg.attrs["holds"]),
            "witness": None if witness is None else witness.tolist()}


def _read_all(h, path):
    attrs = {k: decode_str(h.attrs[k]) for k in ("schema_version", "pwactl_version", "spec_hash",
                                                 "created")}
    problem = _read_problem(h)
    if problem.spec_text and problem.spec_hash and \
            hashlib.sha256(problem.spec_text.encode("utf-8")).hexdigest() != problem.spec_hash:
        raise ValueError("spec/text does not match its spec_hash")  # (a scalar: no checksum)
    layers, laws, geometry = {}, {}, {}
    for key in sorted(h["phases"]):
        g = h["phases"][key]
        name = decode_str(g.attrs["name"])
        layers[name] = _read_layers(g, name, g["diagnostics"][()], decode_str(g.attrs["stop_reason"]),
                                    _read_handover(g))
        if int(g.attrs["has_law"]):
            laws[name], geometry[name] = _read_law(g, name)
    if int(h["phases"].attrs["count"]) != len(layers):
        raise ResultFileError(f"{path}: damaged result file (phase count mismatch)")
    cg = h["checks"]
    checks = None
    if int(cg.attrs["present"]):
        checks = {}
        for key in sorted(cg):
            entry = _json(cg, key)
            checks[entry["name"]] = entry["result"]
    return StoredResult(problem=problem, layers=layers, laws=laws, law_geometry=geometry,
                        checks=checks, attrs=attrs, path=str(path))


def read_result(path) -> StoredResult:
    """Read the whole result file at ``path``.

    Raises
    ------
    ResultFileError
        For anything that is not a complete, readable pwactl result of a supported schema.
    """
    h = open_result(path)
    try:
        return _read_all(h, path)
    except ResultFileError:
        raise
    except ImportError:
        raise
    except Exception as exc:  # missing groups, bad checksums, inconsistent arrays
        raise ResultFileError(f"{path}: damaged result file ({type(exc).__name__}: {exc})") from None
    finally:
        h.close()
