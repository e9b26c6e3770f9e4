"""The stored model equals the model compiled from the stored spec text.

The spec text stored in the result is written to a temporary file and
compiled with :func:`pwactl.load_spec`; the compiled problem is compared with
the problem rebuilt from the file's arrays: names, sample time, every mode's
discrete ``A, B, f`` and domain, every phase's modes, constraints, target,
cost, hand-over and a robust phase's uncertainty (vertex models, disturbance
box W, parameter box).  Sets are compared as sets (two containment tests), not
row by row, so a different but equivalent H-representation passes.
"""

from __future__ import annotations

import hashlib
import os
import tempfile

import numpy as np

from pwactl.errors import SpecError
from pwactl.geometry.operations import contains
from pwactl.geometry.tolerances import CONTAIN_TOL, REL_TOL

from .report import Failure

__all__ = ["model_items", "model_evaluate", "compile_spec_text", "model_differences"]


def compile_spec_text(text, name="stored-spec"):
    """Compile spec ``text`` (through a temporary file) into a Problem."""
    from pwactl.spec import load_spec

    fd, path = tempfile.mkstemp(prefix=f"pwactl-verify-{name}-", suffix=".toml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        return load_spec(path)
    finally:
        os.unlink(path)


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    return bool(np.allclose(a, b, rtol=1e3 * REL_TOL, atol=1e3 * REL_TOL))


def _same_set(P, Q):
    if P.dim != Q.dim:
        return False
    return contains(P, Q, CONTAIN_TOL) and contains(Q, P, CONTAIN_TOL)


def model_differences(stored, compiled):
    """List of human-readable differences between two Problems (empty: equal)."""
    diffs = []
    for attr in ("states", "inputs"):
        if tuple(getattr(stored, attr)) != tuple(getattr(compiled, attr)):
            diffs.append(f"{attr}: stored {getattr(stored, attr)} vs spec {getattr(compiled, attr)}")
    if diffs:
        return diffs
    if stored.input_delay != compiled.input_delay:
        diffs.append(f"system.input_delay: stored {stored.input_delay} vs spec "
                     f"{compiled.input_delay}")
    if not _close(stored.Ts, compiled.Ts):
        diffs.append(f"Ts: stored {stored.Ts} vs spec {compiled.Ts}")
    names_s = [md.name for md in stored.modes]
    names_c = [md.name for md in compiled.modes]
    if names_s != names_c:
        return diffs + [f"modes: stored {names_s} vs spec {names_c}"]
    for ms, mc in zip(stored.modes, compiled.modes):
        for a in ("A", "B", "f"):
            if not _close(getattr(ms, a), getattr(mc, a)):
                diffs.append(f"modes.{ms.name}.{a} differs")
        if not _same_set(ms.domain, mc.domain):
            diffs.append(f"modes.{ms.name}.domain differs")
    names_s = [p.name for p in stored.phases]
    names_c = [p.name for p in compiled.phases]
    if names_s != names_c:
        return diffs + [f"phases: stored {names_s} vs spec {names_c}"]
    for ps, pc in zip(stored.phases, compiled.phases):
        key = f"phases.{ps.name}"
        if tuple(ps.modes) != tuple(pc.modes):
            diffs.append(f"{key}.modes: stored {ps.modes} vs spec {pc.modes}")
        if (ps.hands_over_to or None) != (pc.hands_over_to or None):
            diffs.append(f"{key}.hands_over_to: stored {ps.hands_over_to} vs spec {pc.hands_over_to}")
        for a in ("constraints", "X", "U", "target"):
            if not _same_set(getattr(ps, a), getattr(pc, a)):
                diffs.append(f"{key}.{a} differs")
        for a in ("Q", "R", "P", "x_ref", "u_ref"):
            if not _close(getattr(ps.cost, a), getattr(pc.cost, a)):
                diffs.append(f"{key}.cost.{a} differs")
        diffs += _uncertainty_differences(key, getattr(ps, "uncertainty", None),
                                          getattr(pc, "uncertainty", None))
    return diffs


def _uncertainty_differences(key, us, uc):
    """A robust phase's claim is about its stored vertex models and disturbance box: they
    must be the ones the spec compiles to (per mode the same vertex models in the same
    order, the same W and parameter box)."""
    if us is None or uc is None:
        return [] if us is None and uc is None else \
            [f"{key}.uncertainty: stored {'none' if us is None else 'a robust plant'} vs spec "
             f"{'none' if uc is None else 'a robust plant'}"]
    diffs = []
    if sorted(us.parameters) != sorted(uc.parameters) or not all(
            _close(us.parameters[k], uc.parameters[k]) for k in us.parameters):
        diffs.append(f"{key}.uncertainty.parameters differ")
    for a in ("w_lo", "w_hi"):
        if not _close(getattr(us, a), getattr(uc, a)):
            diffs.append(f"{key}.uncertainty.{a} (disturbance + gap bound) differs")
    vs, vc = us.vertex_models, uc.vertex_models
    if len(vs) != len(vc) or any(len(a) != len(b) for a, b in zip(vs, vc)) or not all(
            _close(x, y) for a, b in zip(vs, vc) for ma, mb in zip(a, b) for x, y in zip(ma, mb)):
        diffs.append(f"{key}.uncertainty.vertex_models differ")
    return diffs


def model_items(ctx, phase):
    """A single item, on the first phase only (the model is file-wide)."""
    return ["model"] if phase == ctx.phase_names[0] else []


def model_evaluate(ctx, phase, _item):
    """Compile the stored spec text and compare it with the stored model."""
    prob = ctx.raw_problem
    text = prob.spec_text or ""
    if not text.strip():
        return -np.inf, Failure(-1, "the file stores no spec text", what="model")
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
    if prob.spec_hash and digest != prob.spec_hash:
        return -np.inf, Failure(-1, f"spec hash {prob.spec_hash[:12]}... does not match the stored "
                                f"text ({digest[:12]}...)", what="model")
    try:
        compiled = compile_spec_text(text)
    except SpecError as exc:
        return -np.inf, Failure(-1, f"stored spec text does not compile: {exc.message}", what="model")
    diffs = model_differences(prob, compiled)
    if diffs:
        return -np.inf, Failure(-1, "; ".join(diffs[:6]) + (" ..." if len(diffs) > 6 else ""),
                                what="model")
    return 0.0, None
