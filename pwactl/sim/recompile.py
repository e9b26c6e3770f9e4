"""The plant of a simulation, recompiled from the problem's stored spec text.

Two edits of the text are made, each on one ``key = value`` line of one table: parameter
overrides in ``[parameters]`` (the sweep's perturbed plants) and ``[system] input_delay``
set to 0 (the delay-free plant of a delay-aware result, whose compiled modes are the
augmented discrete ones and carry no continuous model).  Every edit is checked by parsing
the edited text: it must differ from the original in exactly the edited keys.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tempfile
import tomllib
import weakref

from pwactl.errors import SimulationError
from pwactl.geometry.tolerances import REL_TOL

__all__ = ["recompiled", "delay_free", "plant_problem"]

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\"' +-]+?)\s*\]\s*(#.*)?$")

#: delay_free results, per problem object (a problem is immutable)
_DELAY_FREE = weakref.WeakKeyDictionary()


def _table_span(lines, table):
    """``(start, end)`` line indices of ``[table]``'s body, or None."""
    start = next((k for k, ln in enumerate(lines)
                  if (h := _HEADER.match(ln)) and h.group(1) == table), None)
    if start is None:
        return None
    end = next((k for k in range(start + 1, len(lines)) if _HEADER.match(lines[k])), len(lines))
    return start + 1, end


def _replace(lines, table, key, value, why, source):
    span = _table_span(lines, table)
    pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
    hits = [] if span is None else [k for k in range(*span) if pat.match(lines[k])]
    if len(hits) != 1:
        raise SimulationError(f"{source}: {why}: {table}.{key}: expected one line "
                              f"'{key} = ...' in [{table}] of the stored spec to rewrite, "
                              f"found {len(hits)}")
    lines[hits[0]] = f"{key} = {value}  # {why}\n"


def _edited_text(problem, overrides, input_delay):
    text, source = problem.spec_text, problem.source
    lines = text.splitlines(keepends=True)
    for name, value in overrides.items():
        _replace(lines, "parameters", name, repr(float(value)), "sweep override", source)
    if input_delay is not None:
        _replace(lines, "system", "input_delay", str(int(input_delay)),
                 "the simulated plant's model", source)
    out = "".join(lines)
    # the edit must change exactly the keys asked for (a line matched inside another
    # construct, a multi-line value, would show here)
    want = tomllib.loads(text)
    for name, value in overrides.items():
        want.setdefault("parameters", {})[name] = float(value)
    if input_delay is not None:
        want["system"]["input_delay"] = int(input_delay)
    if tomllib.loads(out) != want:
        raise SimulationError(f"{source}: cannot rewrite the stored spec text for the "
                              "simulated plant (a key's value spans several lines?)")
    return out


def recompiled(problem, overrides=None, input_delay=None):
    """``problem`` recompiled from its spec text with parameter ``overrides`` (name ->
    value) and ``[system] input_delay`` replaced when given; ``source`` stays the
    problem's.  Without any change, ``problem`` itself."""
    overrides = dict(overrides or {})
    if not overrides and (input_delay is None or int(input_delay) == problem.input_delay):
        return problem
    if not problem.spec_text:
        raise SimulationError(f"{problem.source}: the problem carries no spec text to recompile")
    from pwactl.spec import load_spec

    text = _edited_text(problem, overrides, input_delay)
    fd, tmp = tempfile.mkstemp(prefix=".pwactl-plant-", suffix=".toml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        try:
            pb = load_spec(tmp)
        except ValueError as exc:  # a SpecError names the temporary file: say which case
            detail = str(exc).replace(tmp, "the perturbed spec")
            what = ", ".join(f"{k} = {v:g}" for k, v in overrides.items()) or \
                f"input_delay = {input_delay}"
            raise SimulationError(f"{problem.source}: sweep: with {what}: {detail}") from None
    finally:
        os.unlink(tmp)
    for name, v in overrides.items():
        if abs(pb.parameters[name] - float(v)) > REL_TOL * max(1.0, abs(float(v))):
            raise SimulationError(f"sweep: override of {name} did not take effect")
    return dataclasses.replace(pb, source=problem.source)


def delay_free(problem):
    """The delay-free problem of a delay-aware one (``problem`` itself when it has no
    input delay): the spec text recompiled with ``input_delay = 0``, its modes the
    plant's own (with the continuous model of a ``zoh`` spec) over the first
    ``problem.n_plant`` states.  Cached per problem object."""
    if not problem.input_delay:
        return problem
    out = _DELAY_FREE.get(problem)
    if out is None:
        out = recompiled(problem, input_delay=0)
        if out.states != problem.states[:problem.n_plant] or \
                [md.name for md in out.modes] != [md.name for md in problem.modes]:
            raise SimulationError(f"{problem.source}: the stored spec text does not compile "
                                  "to this result's plant (states or modes differ)")
        _DELAY_FREE[problem] = out
    return out


def plant_problem(problem, overrides=None):
    """The plant a sweep case simulates: the delay-free problem with ``overrides``."""
    if not overrides:
        return delay_free(problem)
    return recompiled(problem, overrides, input_delay=0 if problem.input_delay else None)
