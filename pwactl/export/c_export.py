"""Writing the exported C controller for the laws of a result file (``pwactl export``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pwactl.errors import OutputError, PwactlError
from pwactl.files import atomic_write_all

from .c_code import generate_c, prepare_phase

__all__ = ["ExportResult", "export_c", "HEADER_NAME"]

HEADER_NAME = "pwactl_controller"


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_c` wrote.

    Attributes
    ----------
    header, source : pathlib.Path
    phases : dict
        Per phase name: ``{"function", "tree" (TreeStats.as_dict()), "table_bytes",
        "table_parts" (those bytes by part, see :func:`~pwactl.export.c_code.generate_c`),
        "bound_rows" (a clipped law's, else 0), "build_seconds", "lps", "box_lo",
        "box_hi"}`` (the root box of the tree, in the user's units).
    """

    header: Path
    source: Path
    phases: dict


#: ``export_c``'s ``problem`` when not given: a dict of laws then needs it said.
_NO_PROBLEM_GIVEN = object()


def export_c(laws, out_dir, phase=None, float32=False, spec_hash="", state_names=None,
             input_names=None, version="", log=None, problem=_NO_PROBLEM_GIVEN,
             **tree_options) -> ExportResult:
    """Generate ``pwactl_controller.h`` / ``.c`` in ``out_dir`` for ``laws``.

    ``pwactl.export(ctrl, DIR)`` exports a loaded result as ``pwactl export`` does.

    Parameters
    ----------
    laws : Controller or dict[str, PiecewiseAffineLaw]
        A loaded result (``pwactl.load``: its laws, problem, spec hash and names), or phase
        name -> law (``ctrl.laws``), which then needs ``problem``.
    out_dir : path
        Created if missing; files are written under a temporary name and
        renamed into place.
    phase : str, optional
        Export only this phase, with unsuffixed function names.  Without it,
        a single phase gets unsuffixed names and several phases get one
        suffixed set of functions each (``pwactl_eval_<phase>``).
    float32 : bool
        Store tables as ``float`` (see :mod:`pwactl.export.float32`).
    problem : pwactl.model.Problem or None
        The result's problem (``ctrl.problem``): its scaled coordinates, each phase's
        admissible inputs and target (see :func:`~pwactl.export.c_code.prepare_phase`).
        Required with a dict of laws; ``None`` only for bare laws that have none (the C
        then neither bounds the inputs nor knows a target).
    tree_options
        Passed to :func:`pwactl.locate.build_search_tree`.
    """
    if hasattr(laws, "laws") and hasattr(laws, "problem"):  # a Controller
        ctrl = laws
        laws = {name: ctrl.laws[name] for name in ctrl.phase_names}
        problem = ctrl.problem if problem is _NO_PROBLEM_GIVEN else problem
        spec_hash = spec_hash or str(ctrl.attrs.get("spec_hash", ""))
        state_names = state_names or list(ctrl.problem.states)
        input_names = input_names or list(ctrl.problem.inputs)
    elif problem is _NO_PROBLEM_GIVEN:
        raise TypeError("export_c(laws, ...): give problem=ctrl.problem (the inputs the C must "
                        "keep and the targets; without them its inputs are unbounded), or "
                        "export the Controller itself: pwactl.export(ctrl, DIR); problem=None "
                        "only for bare laws without constraints")
    if phase is not None:
        if phase not in laws:
            raise PwactlError(f"--phase: unknown phase {phase!r}; phases are "
                              f"{', '.join(laws) or '(none)'}")
        names = [phase]
    else:
        names = list(laws)
    if not names:
        raise PwactlError("the result file holds no law to export")
    prepared = []
    for name in names:
        if log is not None:
            log(f"{name}: building the search tree of {len(laws[name])} regions ...")
        prepared.append(prepare_phase(name, laws[name], float32=float32, problem=problem,
                                      **tree_options))
    header, source, nbytes, parts = generate_c(prepared, spec_hash=spec_hash, header_name=HEADER_NAME,
                                        state_names=state_names, input_names=input_names,
                                        version=version)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--c {out_dir}: cannot make the directory "
                          f"({exc.strerror or exc})") from None
    h, c = out / f"{HEADER_NAME}.h", out / f"{HEADER_NAME}.c"
    atomic_write_all({h: header, c: source})
    suffixed = len(prepared) > 1
    info = {}
    for p in prepared:
        info[p.name] = {"function": "pwactl_eval" + ("_" + p.symbol if suffixed else ""),
                        "tree": p.tree.stats().as_dict(), "table_bytes": nbytes[p.name],
                        "table_parts": parts[p.name],
                        "bound_rows": (0 if p.law.bounds is None
                                       else int(p.law.bounds.offsets[-1])),
                        "build_seconds": p.tree.build_info["seconds"],
                        "lps": p.tree.build_info["lps"],
                        "box_lo": p.frame.to_x(p.tree.box_lo).tolist(),
                        "box_hi": p.frame.to_x(p.tree.box_hi).tolist()}
    return ExportResult(header=h, source=c, phases=info)
