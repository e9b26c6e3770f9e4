"""Write a synthesis result and its explicit laws to one HDF5 file.

The only module that writes result files.  The layout is documented in
``docs/hdf5-layout.md``; names and dtypes come from :mod:`pwactl.store.schema`.
The file is written under a temporary name in the target directory, flushed
and fsynced, then ``os.replace``'d into place, so a reader never sees a
half-written result.
"""

from __future__ import annotations

import json
import shutil
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from pwactl.files import atomic_path
from pwactl.law.table import law_geometry
from pwactl.scaling import Scaling
from pwactl.store.schema import (CHUNK_MIN_ROWS, CHUNK_ROWS, FORMAT_MARKER, GZIP_LEVEL,
                                 SCHEMA_VERSION, STEP_ATTRIBUTE, STEP_DTYPE, STEP_FIELDS, encode_str,
                                 encode_str_array, group_name)

__all__ = ["write_result", "write_checks"]


# -- low-level helpers ------------------------------------------------------------------------
def _put(group, name, data, dtype):
    """Create dataset ``name`` with an explicit dtype and a fletcher32 checksum (so a flipped
    byte fails the read); large ones chunked and gzipped, small ones one chunk.  Scalars and
    empty arrays cannot be chunked: they are stored plain."""
    arr = np.ascontiguousarray(np.asarray(data, dtype=dtype))
    if arr.ndim >= 1 and arr.shape[0] >= CHUNK_MIN_ROWS:
        chunks = (min(CHUNK_ROWS, arr.shape[0]),) + arr.shape[1:]
        return group.create_dataset(name, data=arr, dtype=dtype, chunks=chunks, compression="gzip",
                                    compression_opts=GZIP_LEVEL, shuffle=True, fletcher32=True)
    if arr.ndim >= 1 and arr.size:
        return group.create_dataset(name, data=arr, dtype=dtype, chunks=arr.shape,
                                    fletcher32=True)
    return group.create_dataset(name, data=arr, dtype=dtype)


def _put_names(group, name, names):
    """A list of names: a 1-D fixed-length ``|S<k>`` array, checksummed like every array."""
    arr = encode_str_array(names)
    return _put(group, name, arr, arr.dtype)


def _put_polytope(group, prefix, P):
    _put(group, f"{prefix}_A", P.A.reshape(P.n_rows, P.dim), "<f8")
    _put(group, f"{prefix}_b", P.b, "<f8")


def _put_stack(group, rows, b, offsets):
    _put(group, "rows", rows, "<f8")
    _put(group, "b", b, "<f8")
    _put(group, "offsets", offsets, "<i8")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store a {type(obj).__name__} in a result file")


def _put_json(group, name, obj):
    text = json.dumps(obj, default=_json_default, sort_keys=True, allow_nan=True)
    group.create_dataset(name, data=encode_str(text))


def _set_opt_attr(g, key, value, kind):
    """Set attribute ``key`` unless ``value`` is None (absent attribute = None)."""
    if value is None:
        return
    if kind == "int":
        g.attrs[key] = np.int64(value)
    elif kind == "float":
        g.attrs[key] = np.float64(value)
    else:
        g.attrs[key] = encode_str(value)


def _put_opt(g, key, value):
    """Create float64 dataset ``key`` unless ``value`` is None (absent dataset = None)."""
    if value is not None:
        _put(g, key, value, "<f8")


# -- the compiled problem ---------------------------------------------------------------------
def _write_model(g, problem):
    g.attrs["name"] = encode_str(problem.name)
    g.attrs["Ts"] = np.float64(problem.Ts)
    g.attrs["n"] = np.int64(problem.n)
    g.attrs["m"] = np.int64(problem.m)
    g.attrs["source"] = encode_str(problem.source)
    g.attrs["discretization"] = encode_str(getattr(problem, "discretization", "zoh"))
    g.attrs["description"] = encode_str(getattr(problem, "description", ""))
    if problem.input_delay:
        g.attrs["input_delay"] = np.int64(problem.input_delay)
    _put_names(g, "states", problem.states)
    _put_names(g, "inputs", problem.inputs)
    _put_json(g, "units", dict(problem.units))
    names = sorted(problem.parameters)
    _put_names(g, "parameter_names", names)
    _put(g, "parameter_values", [float(problem.parameters[k]) for k in names], "<f8")
    modes = g.create_group("modes")
    for i, md in enumerate(problem.modes):
        mg = modes.create_group(group_name(i))
        mg.attrs["name"] = encode_str(md.name)
        _put(mg, "A", md.A, "<f8")
        _put(mg, "B", md.B, "<f8")
        _put(mg, "f", md.f, "<f8")
        _put(mg, "domain_H", md.domain.A.reshape(md.domain.n_rows, md.domain.dim), "<f8")
        _put(mg, "domain_K", md.domain.b, "<f8")
        for key in ("Ac", "Bc", "fc"):
            _put_opt(mg, key, getattr(md, key))
    phases = g.create_group("phases")
    for i, ph in enumerate(problem.phases):
        _write_phase_def(phases.create_group(group_name(i)), ph)
    if problem.simulation is not None:
        _write_simulation(g.create_group("simulation"), problem.simulation)


def _write_phase_def(pg, ph):
    pg.attrs["name"] = encode_str(ph.name)
    _set_opt_attr(pg, "hands_over_to", ph.hands_over_to, "str")
    _put_names(pg, "modes", ph.modes)
    for key in ("constraints", "X", "U", "target"):
        _put_polytope(pg, key, getattr(ph, key))
    cg = pg.create_group("cost")
    for key in ("Q", "R", "P", "x_ref", "u_ref"):
        _put(cg, key, getattr(ph.cost, key), "<f8")
    yg = pg.create_group("synthesis")  # how the layers were computed (the law depends on it)
    yg.attrs["sliver_ratio"] = np.float64(ph.synthesis.sliver_ratio)
    _set_opt_attr(yg, "max_rows", ph.synthesis.max_rows, "int")
    yg.attrs["margin"] = np.float64(ph.synthesis.margin)
    yg.attrs["law"] = encode_str(ph.synthesis.law)
    _set_opt_attr(yg, "approx_depth", ph.synthesis.approx_depth, "float")  # absent: None
    yg.attrs["row_growth"] = np.float64(ph.synthesis.row_growth)
    yg.attrs["exact_steps"] = np.int64(ph.synthesis.exact_steps)
    if ph.uncertainty is not None:
        _write_uncertainty(pg.create_group("uncertainty"), ph.uncertainty)
    sg = pg.create_group("stop")
    st = ph.stop
    _set_opt_attr(sg, "max_steps", st.max_steps, "int")
    _set_opt_attr(sg, "max_regions", st.max_regions, "int")
    _set_opt_attr(sg, "time_limit", st.time_limit, "float")
    sg.attrs["until_converged"] = np.int8(bool(st.until_converged))
    cover = st.until_covers
    if cover is None:
        sg.attrs["until_covers"] = encode_str("none")
    elif cover.points is not None:
        sg.attrs["until_covers"] = encode_str("points")
        _put(sg, "cover_points", np.atleast_2d(cover.points), "<f8")
    elif cover.box is not None:
        sg.attrs["until_covers"] = encode_str("box")
        _put_polytope(sg, "cover_box", cover.box)
    elif cover.polytope is not None:
        sg.attrs["until_covers"] = encode_str("set" if cover.hull_points is None else "hull")
        _put_polytope(sg, "cover_set", cover.polytope)
        if cover.hull_points is not None:
            _put(sg, "cover_hull_points", np.atleast_2d(cover.hull_points), "<f8")
    else:
        sg.attrs["until_covers"] = encode_str("phase")
        sg.attrs["cover_phase"] = encode_str(cover.phase)


def _write_uncertainty(ug, unc):
    """``phases/NNN/uncertainty``: the parameter box, disturbance, vertex models, gap."""
    names = list(unc.parameters)
    _put_names(ug, "parameter_names", names)
    _put(ug, "parameter_lo", [unc.parameters[k][0] for k in names], "<f8")
    _put(ug, "parameter_hi", [unc.parameters[k][1] for k in names], "<f8")
    for key in ("disturbance_lo", "disturbance_hi", "gap_lo", "gap_hi"):
        _put(ug, key, getattr(unc, key), "<f8")
    vg = ug.create_group("vertex_models")
    for i, models in enumerate(unc.vertex_models):
        mg = vg.create_group(group_name(i))
        _put(mg, "A", np.array([A for A, _, _ in models]), "<f8")
        _put(mg, "B", np.array([B for _, B, _ in models]), "<f8")
        _put(mg, "f", np.array([f for _, _, f in models]), "<f8")
    n = len(unc.gap_lo)
    _put(ug, "gap_levels_points_per_axis", [g for g, _, _ in unc.gap_levels], "<i8")
    _put(ug, "gap_levels_lo", np.array([lo for _, lo, _ in unc.gap_levels]).reshape(-1, n),
         "<f8")
    _put(ug, "gap_levels_hi", np.array([hi for _, _, hi in unc.gap_levels]).reshape(-1, n),
         "<f8")


def _write_simulation(sg, sim):
    _put(sg, "x0", sim.x0, "<f8")
    sg.attrs["t_end"] = np.float64(sim.t_end)
    _set_opt_attr(sg, "lq_Qi", sim.lq_Qi, "float")
    for key in ("lq_Q", "lq_R", "u0"):
        _put_opt(sg, key, getattr(sim, key, None))
    for key in ("initial_condition", "initial_mode", "lq_mode"):
        _set_opt_attr(sg, key, getattr(sim, key, None), "str")
    _put_json(sg, "setpoints", dict(sim.setpoints))
    _put_json(sg, "options", dict(sim.options))


# -- per phase: layers, law, diagnostics ------------------------------------------------------
def _write_layers(g, pl, n):
    pieces = [p for layer in pl.layers for p in layer]
    counts = [len(layer) for layer in pl.layers]
    g.attrs["n_layers"] = np.int64(len(pl.layers))
    _put(g, "layer_offsets", np.concatenate([[0], np.cumsum(counts)]), "<i8")
    polys = [p.polytope for p in pieces]
    nrows = np.array([P.n_rows for P in polys], dtype=np.int64)
    rows = np.vstack([P.A for P in polys]) if polys else np.zeros((0, n))
    b = np.concatenate([P.b for P in polys]) if polys else np.zeros(0)
    _put_stack(g, rows.reshape(-1, n), b, np.concatenate([[0], np.cumsum(nrows)]))
    _put(g, "layer", [p.layer for p in pieces], "<i8")
    _put(g, "mode", [p.mode for p in pieces], "<i8")
    _put(g, "successor", [p.successor for p in pieces], "<i8")


def _write_law(g, law, n, m, scaling=None):
    R = len(law)
    _put_stack(g, law.regions.rows, law.regions.b, law.regions.offsets)
    _put(g, "F", np.asarray(law.F).reshape(R, m, n), "<f8")
    _put(g, "G", np.asarray(law.G).reshape(R, m), "<f8")
    for key in ("layer", "mode", "piece", "successor"):
        _put(g, key, getattr(law, key), "<i8")
    if law.bounds is not None:
        bd = law.bounds
        _put(g, "bound_F", np.asarray(bd.F).reshape(-1, n), "<f8")
        _put(g, "bound_G", np.asarray(bd.G).reshape(-1), "<f8")
        _put(g, "bound_side", np.asarray(bd.side).reshape(-1), "<i1")
        _put(g, "bound_offsets", np.asarray(bd.offsets).reshape(R + 1), "<i8")
    centre, radius, lo, hi = law_geometry(law, scaling)
    _put(g, "chebyshev_centre", centre, "<f8")
    _put(g, "chebyshev_radius", radius, "<f8")
    _put(g, "bbox_lo", lo, "<f8")
    _put(g, "bbox_hi", hi, "<f8")


def _write_diagnostics(g, rows):
    table = np.zeros(len(rows), dtype=STEP_DTYPE)
    for i, row in enumerate(rows):
        for key in STEP_FIELDS:
            value = getattr(row, STEP_ATTRIBUTE.get(key, key))
            table[i][key] = str(value).encode("utf-8") if key == "volume_method" else value
    _put(g, "diagnostics", table, STEP_DTYPE)


def _write_phase_result(g, pl, law, n, m, scaling=None):
    g.attrs["name"] = encode_str(pl.phase)
    g.attrs["stop_reason"] = encode_str(pl.stop_reason)
    ho = pl.handover
    hg = g.create_group("handover")
    hg.attrs["present"] = np.int8(ho is not None)
    if ho is not None:
        _set_opt_attr(hg, "next", ho.get("next"), "str")
        hg.attrs["holds"] = np.int8(bool(ho.get("holds")))
        witness = ho.get("witness")
        if witness is not None:
            _put(hg, "witness", np.asarray(witness, dtype=np.float64).reshape(-1), "<f8")
    _write_layers(g.create_group("layers"), pl, n)
    g.attrs["has_law"] = np.int8(law is not None)
    if law is not None:
        _write_law(g.create_group("law"), law, n, m, scaling)
    _write_diagnostics(g, pl.diagnostics)


# -- checks -----------------------------------------------------------------------------------
def _write_checks_group(h, checks):
    if "checks" in h:
        del h["checks"]
    cg = h.create_group("checks")
    cg.attrs["present"] = np.int8(checks is not None)
    for i, name in enumerate(sorted(checks or {})):
        _put_json(cg, group_name(i), {"name": name, "result": checks[name]})


# -- entry points -----------------------------------------------------------------------------
def write_result(path, synthesis_result, laws, checks=None):
    """Write ``synthesis_result`` and its ``laws`` to the HDF5 file ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        Destination; replaced atomically (written to a temporary name first).
    synthesis_result : pwactl.results.SynthesisResult
        The problem and, per phase, its layers, diagnostics, stop reason and hand-over result.
    laws : dict of str to PiecewiseAffineLaw
        Explicit law per phase name (phases without one are stored without a ``law`` group).
    checks : dict or None
        ``{check name: JSON-serialisable result}``; see :func:`write_checks`.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    from pwactl.version import __version__

    path = Path(path)
    problem = synthesis_result.problem
    with atomic_path(path) as tmp, h5py.File(tmp, "w", libver="earliest") as h:
        h.attrs["format"] = encode_str(FORMAT_MARKER)
        h.attrs["schema_version"] = encode_str(SCHEMA_VERSION)
        h.attrs["pwactl_version"] = encode_str(__version__)
        h.attrs["spec_hash"] = encode_str(problem.spec_hash)
        h.attrs["created"] = encode_str(datetime.now(timezone.utc).isoformat(timespec="seconds"))
        spec = h.create_group("spec")
        spec.create_dataset("text", data=encode_str(problem.spec_text))
        spec.attrs["source"] = encode_str(problem.source)
        spec.attrs["spec_hash"] = encode_str(problem.spec_hash)
        _write_model(h.create_group("model"), problem)
        phases = h.create_group("phases")
        phases.attrs["count"] = np.int64(len(synthesis_result.phases))
        for i, pl in enumerate(synthesis_result.phases):
            _write_phase_result(phases.create_group(group_name(i)), pl, laws.get(pl.phase),
                                problem.n, problem.m, Scaling.from_problem(problem))
        _write_checks_group(h, checks)
    return path


def write_checks(path, checks):
    """Replace the ``/checks`` group of an existing result file (atomically).

    Parameters
    ----------
    path : str or os.PathLike
        An existing pwactl result file (validated by the reader first).
    checks : dict
        ``{check name: result}``; each result must be JSON-serialisable
        (numbers, strings, bools, lists, dicts, numpy arrays).  Stored as one
        fixed-length UTF-8 JSON string per check, sorted by name.
    """
    from pwactl.store.reader import open_result

    path = Path(path)
    open_result(path).close()  # refuses foreign / damaged files with ResultFileError
    with atomic_path(path) as tmp:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as h:
            _write_checks_group(h, checks)
    return path
