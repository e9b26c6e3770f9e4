"""The plant of a simulation, recompiled from the problem's stored spec text.

Two changes are made to the parsed spec (:func:`pwactl.spec.load_spec`'s
``parameter_values`` and ``input_delay``, so any TOML layout of the tables works): parameter
overrides in ``[parameters]`` (the sweep's perturbed plants) and ``[system] input_delay``
set to 0 (the delay-free plant of a delay-aware result, whose compiled modes are the
augmented discrete ones and carry no continuous model).  The text used to be edited line by
line, which failed on an inline ``parameters = { ... }`` table.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import weakref

from pwactl.errors import SimulationError
from pwactl.geometry.tolerances import REL_TOL

__all__ = ["recompiled", "delay_free", "plant_problem"]

#: delay_free results, per problem object (a problem is immutable)
_DELAY_FREE = weakref.WeakKeyDictionary()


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

    fd, tmp = tempfile.mkstemp(prefix=".pwactl-plant-", suffix=".toml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(problem.spec_text)
        try:
            pb = load_spec(tmp, parameter_values=overrides, input_delay=input_delay)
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
