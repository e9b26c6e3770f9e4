"""``pwactl mpqp PROBLEM.npz -o SOL.h5 [--json]``: solve a stand-alone mp-QP.

The .npz holds ``H f F A b B`` and either ``thmin thmax`` (a box) or ``Ath bth``
(a polytope) for  min ½ z'Hz + (f + Fθ)'z  s.t.  A z <= b + Bθ,  θ ∈ Θ.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import click
import numpy as np
# The LP fallback of the solver (HiGHS, through scipy.optimize) is imported with the command
# rather than inside the first solve that needs it (0.3-0.9 s; most large problems do).
import scipy.optimize  # noqa: F401

from pwactl import __version__
from pwactl.errors import SpecError
from pwactl.geometry.polytope import Polytope
from pwactl.mpqp import solve_mpqp, validate_mpqp
from pwactl.mpqp.solution_file import write_mpqp_solution

_REQUIRED = ("H", "f", "F", "A", "b", "B")


def load_problem(path):
    """Read and validate the .npz; return ``(args, theta_set)``; :class:`SpecError` when bad."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        why = "not a zip archive" if not zipfile.is_zipfile(path) and Path(path).is_file() \
            else str(exc)  # numpy's own text suggests unpickling for any non-.npz file
        raise SpecError(path, "", f"not a readable .npz file ({why})") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise SpecError(path, missing[0], f"missing key; expected keys {' '.join(_REQUIRED)} "
                                          "and thmin thmax or Ath bth")
    for k, v in data.items():
        if v.dtype.kind not in "fiub":
            raise SpecError(path, k, f"expected a numeric array, got dtype {v.dtype}")
    H = np.atleast_2d(data["H"].astype(np.float64))
    if H.ndim != 2 or H.shape[0] != H.shape[1]:
        raise SpecError(path, "H", f"expected a square matrix, got shape {data['H'].shape}")
    F = data["F"]
    nth = F.shape[1] if F.ndim == 2 else (1 if F.ndim <= 1 else None)
    if ("thmin" in data or "thmax" in data) and ("Ath" in data or "bth" in data):
        raise SpecError(path, "thmin", "give the parameter set as thmin/thmax (a box) or as "
                        "Ath/bth (a polytope), not both")
    if "thmin" in data and "thmax" in data:
        lo, hi = data["thmin"].reshape(-1).astype(float), data["thmax"].reshape(-1).astype(float)
        if lo.shape != hi.shape or (nth is not None and lo.size != nth):
            raise SpecError(path, "thmin", f"thmin/thmax must both have ntheta={nth} entries, "
                                           f"got {lo.size} and {hi.size}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(lo > hi):
            raise SpecError(path, "thmin", "expected finite bounds with thmin <= thmax")
        theta = Polytope.from_box(lo, hi)
    elif "Ath" in data and "bth" in data:
        Ath = np.atleast_2d(data["Ath"].astype(float))
        bth = data["bth"].reshape(-1).astype(float)
        if Ath.shape[0] != bth.size or (nth is not None and Ath.shape[1] != nth):
            raise SpecError(path, "Ath", f"expected Ath of shape ({bth.size}, {nth}), got {Ath.shape}")
        if not (np.all(np.isfinite(Ath)) and np.all(np.isfinite(bth))):
            raise SpecError(path, "Ath", "expected finite entries")
        theta = Polytope(Ath, bth)
    else:
        raise SpecError(path, "thmin", "missing parameter set: give thmin and thmax, or Ath and bth")
    try:
        args = validate_mpqp(H, data["f"], data["F"], data["A"], data["b"], data["B"], theta)
    except ValueError as exc:
        key = str(exc).split(" ", 1)[0]
        raise SpecError(path, key if key in _REQUIRED else "", str(exc)) from None
    from pwactl.geometry.operations import bounding_box
    lo, hi = bounding_box(theta)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise SpecError(path, "Ath", "the parameter set must be bounded and non-empty")
    return args, theta


@click.command("mpqp")
@click.argument("problem", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Solution file (HDF5) to write.")
@click.option("--json", "as_json", is_flag=True, help="Print seconds, regions and counters as JSON.")
def command(problem, output, as_json):
    """Solve the mp-QP in PROBLEM.npz and write its explicit solution to SOL.h5."""
    (H, f, F, A, b, B), theta = load_problem(problem)
    sol = solve_mpqp(H, f, F, A, b, B, theta)
    write_mpqp_solution(output, sol, {"H": H, "f": f, "F": F, "A": A, "b": b, "B": B,
                                      "theta_A": theta.A, "theta_b": theta.b},
                        pwactl_version=__version__)
    if as_json:
        click.echo(json.dumps({"seconds": sol.seconds, "regions": len(sol.regions),
                               "counters": sol.counters}, sort_keys=True))
    else:
        click.echo(f"{len(sol.regions)} regions in {sol.seconds:.3f} s -> {output}")
