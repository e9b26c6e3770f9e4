"""The small HDF5 file of ``pwactl mpqp PROBLEM.npz -o SOL.h5`` (layout: ``docs/mpqp-file.md``).

Explicit dtypes, no variable-length types; written under a temporary name in
the target directory and ``os.replace``d into place.
"""

from __future__ import annotations

import os
import tempfile
from datetime import datetime, timezone

import h5py
import numpy as np

from pwactl.errors import ResultFileError
from pwactl.geometry.polytope import Polytope

__all__ = ["MPQP_FILE_FORMAT", "MPQP_SCHEMA_VERSION", "write_mpqp_solution", "read_mpqp_solution"]

MPQP_FILE_FORMAT = "pwactl-mpqp"
MPQP_SCHEMA_VERSION = "1.0"


def _stack(solution):
    nth, nz = solution.ntheta, solution.nz
    R = len(solution.regions)
    counts = np.array([r.polytope.n_rows for r in solution.regions], dtype=np.int64)
    offsets = np.zeros(R + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts)
    rows = (np.vstack([r.polytope.A for r in solution.regions]) if R else np.zeros((0, nth)))
    rhs = (np.concatenate([r.polytope.b for r in solution.regions]) if R else np.zeros(0))
    width = max([len(r.active) for r in solution.regions] + [1])
    active = np.full((R, width), -1, dtype=np.int64)
    for i, r in enumerate(solution.regions):
        active[i, :len(r.active)] = r.active
    K = np.array([r.K for r in solution.regions], dtype=np.float64).reshape(R, nz, nth)
    k = np.array([r.k for r in solution.regions], dtype=np.float64).reshape(R, nz)
    Vq = np.array([r.Vq for r in solution.regions], dtype=np.float64).reshape(R, nth, nth)
    Vl = np.array([r.Vl for r in solution.regions], dtype=np.float64).reshape(R, nth)
    Vc = np.array([r.Vc for r in solution.regions], dtype=np.float64).reshape(R)
    return rows.astype(np.float64), rhs.astype(np.float64), offsets, K, k, Vq, Vl, Vc, active


def write_mpqp_solution(path, solution, problem: dict, *, pwactl_version: str) -> None:
    """Write ``solution`` (an :class:`~pwactl.mpqp.solve.MPQPSolution`) and its problem.

    Parameters
    ----------
    path : str or os.PathLike
    solution : MPQPSolution
    problem : dict
        ``H f F A b B`` and ``theta_A theta_b`` (the parameter set as given).
    pwactl_version : str
        The writer's version (the ``pwactl_version`` attribute), given by the caller so that
        this layer does not import the ``pwactl`` facade.
    """
    path = os.fspath(path)
    rows, rhs, offsets, K, k, Vq, Vl, Vc, active = _stack(solution)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".mpqp-", suffix=".h5.tmp", dir=d)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as h:
            h.attrs["format"] = np.bytes_(MPQP_FILE_FORMAT)
            h.attrs["schema_version"] = np.bytes_(MPQP_SCHEMA_VERSION)
            h.attrs["pwactl_version"] = np.bytes_(pwactl_version)
            h.attrs["created"] = np.bytes_(datetime.now(timezone.utc).isoformat(timespec="seconds"))
            h.attrs["nz"] = np.int64(solution.nz)
            h.attrs["ntheta"] = np.int64(solution.ntheta)
            h.attrs["n_regions"] = np.int64(len(solution.regions))
            h.attrs["seconds"] = np.float64(solution.seconds)
            g = h.create_group("problem")
            for key in ("H", "f", "F", "A", "b", "B", "theta_A", "theta_b"):
                g.create_dataset(key, data=np.asarray(problem[key], dtype=np.float64))
            big = rows.shape[0] > 4096
            opts = {"chunks": True, "compression": "gzip"} if big else {}
            rg = h.create_group("regions")
            rg.create_dataset("rows", data=rows, dtype=np.float64, **opts)
            rg.create_dataset("b", data=rhs, dtype=np.float64, **opts)
            rg.create_dataset("offsets", data=offsets, dtype=np.int64)
            for name, arr in (("K", K), ("k", k), ("Vq", Vq), ("Vl", Vl), ("Vc", Vc)):
                h.create_dataset(name, data=arr, dtype=np.float64)
            h.create_dataset("active", data=active, dtype=np.int64)
            cg = h.create_group("counters")
            for key, val in sorted(solution.counters.items()):
                cg.attrs[key] = np.int64(val)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_mpqp_solution(path):
    """Read a file written by :func:`write_mpqp_solution` back into an ``MPQPSolution``.

    Raises
    ------
    ResultFileError
        Not an mp-QP file, unknown major schema version, or damaged.
    """
    from .solve import CriticalRegion, MPQPSolution

    path = os.fspath(path)
    try:
        h = h5py.File(path, "r")
    except OSError as exc:
        raise ResultFileError(f"{path}: not a readable HDF5 file ({exc})") from None
    with h:
        fmt = h.attrs.get("format", b"")
        fmt = fmt.decode() if isinstance(fmt, bytes) else str(fmt)
        if fmt != MPQP_FILE_FORMAT:
            raise ResultFileError(f"{path}: not a pwactl mp-QP solution (format {fmt!r})")
        ver = h.attrs["schema_version"]
        ver = ver.decode() if isinstance(ver, bytes) else str(ver)
        if ver.split(".")[0] != MPQP_SCHEMA_VERSION.split(".")[0]:
            raise ResultFileError(f"{path}: schema_version {ver} not supported "
                                  f"(this pwactl reads {MPQP_SCHEMA_VERSION.split('.')[0]}.x)")
        try:
            rows = h["regions/rows"][...]
            rhs = h["regions/b"][...]
            off = h["regions/offsets"][...]
            K, k, Vq, Vl, Vc = (h[n][...] for n in ("K", "k", "Vq", "Vl", "Vc"))
            active = h["active"][...]
            counters = {key: int(v) for key, v in h["counters"].attrs.items()}
            seconds = float(h.attrs["seconds"])
            nz, nth = int(h.attrs["nz"]), int(h.attrs["ntheta"])
        except KeyError as exc:
            raise ResultFileError(f"{path}: missing dataset ({exc})") from None
    regions = []
    for i in range(off.size - 1):
        s, e = off[i], off[i + 1]
        act = tuple(int(x) for x in active[i] if x >= 0)
        regions.append(CriticalRegion(Polytope(rows[s:e], rhs[s:e], normalise=False), K[i], k[i],
                                      act, Vq[i], Vl[i], float(Vc[i])))
    return MPQPSolution(regions, counters, seconds, nz, nth)
