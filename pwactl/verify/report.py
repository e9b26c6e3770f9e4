"""What ``pwactl verify`` reports: one :class:`CheckResult` per (check, phase).

A check looks at a number of *items* (regions, layer pieces, sampled states,
pairs of regions ...).  Each item yields a margin — how far the claim holds,
as a signed distance (positive: holds with room to spare, negative: violated)
— and, when it fails, a :class:`Failure` naming the region and a witness point.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Failure", "CheckResult", "VerifyReport"]

_MAX_FAILURES_LISTED = 50


def _plain(v):
    """JSON-friendly copy of ``v`` (numpy scalars and arrays to Python)."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if np.isfinite(v) else (None if np.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


@dataclass(frozen=True)
class Failure:
    """One failing item.

    Attributes
    ----------
    region : int
        Region index in the phase's law table (or piece index, or -1 when the
        item is not a region; ``what`` says which).
    message : str
        What does not hold.
    witness : list of float or None
        A state where it does not hold, when one is known.
    what : str
        ``"region"``, ``"piece"``, ``"pair"``, ``"sample"``, ``"set"`` or ``"model"``.
    other : int
        Second index (the other region of a pair, the successor ...), -1 if none.
    detail : dict or None
        Structured facts of the witness beyond the state (``robust_decrease``: the
        vertex model, the disturbance corner in state units, the row and its violation).
    """

    region: int
    message: str
    witness: list | None = None
    what: str = "region"
    other: int = -1
    detail: dict | None = None

    def to_dict(self):
        d = {"what": self.what, "region": self.region, "other": self.other,
             "message": self.message, "witness": self.witness}
        if self.detail is not None:
            d["detail"] = self.detail
        return _plain(d)


@dataclass
class CheckResult:
    """Outcome of one check on one phase.

    Attributes
    ----------
    name : str
        Check name, e.g. ``"decrease"``.
    phase : str
        Phase name (``"-"`` for checks over the whole file).
    checked : int
        Number of items (regions, pieces, samples, pairs) examined.
    items : int
        Number of items the check has; ``checked < items`` when it stopped at its
        first failure(s) (``max_failures``).
    failures : list of Failure
        The failing items (all of them; the printed table lists a few).
    worst_margin : float
        Smallest margin seen (``nan`` when nothing was measured).
    seconds : float
    notes : dict
        Extra figures (e.g. the overlap count of a layer, volume estimates).
    """

    name: str
    phase: str
    checked: int = 0
    failures: list = field(default_factory=list)
    worst_margin: float = float("nan")
    seconds: float = 0.0
    notes: dict = field(default_factory=dict)
    items: int = -1

    def __post_init__(self):
        if self.items < 0:
            self.items = self.checked

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def cut_short(self) -> bool:
        """True when the check stopped before its last item (at a failure)."""
        return self.checked < self.items

    def to_dict(self):
        return _plain({"name": self.name, "phase": self.phase, "checked": self.checked,
                       "items": self.items, "failures": len(self.failures), "passed": self.passed,
                       "worst_margin": self.worst_margin, "seconds": self.seconds,
                       "failing": [f.to_dict() for f in self.failures[:_MAX_FAILURES_LISTED]],
                       "notes": self.notes})


@dataclass
class VerifyReport:
    """All checks run on one result.

    Attributes
    ----------
    checks : list of CheckResult
        In a fixed order (check order, then phase order), independent of ``workers``.
    source : str
        The file verified (or ``"<memory>"``).
    seconds : float
        Wall time of the whole verification.
    tables : str
        ``"double"``: the stored laws; ``"float32"``: the laws as ``pwactl export
        --float32`` rounds them (``pwactl verify --float32``).
    """

    checks: list
    source: str = "<memory>"
    seconds: float = 0.0
    tables: str = "double"

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(c.passed for c in self.checks)

    @property
    def failed(self) -> list:
        """The checks that failed."""
        return [c for c in self.checks if not c.passed]

    def check(self, name, phase=None):
        """The first check called ``name`` (on ``phase`` when given)."""
        for c in self.checks:
            if c.name == name and (phase is None or c.phase == phase):
                return c
        raise KeyError((name, phase))

    def to_dict(self):
        return {"source": self.source, "tables": self.tables, "passed": self.passed,
                "seconds": self.seconds, "checks": [c.to_dict() for c in self.checks]}

    def to_json(self, indent=2) -> str:
        """The report as a JSON document (same fields as the printed table)."""
        return json.dumps(self.to_dict(), indent=indent)

    def table(self, max_failures=5) -> str:
        """The report as a fixed-width text table, followed by the failing items."""
        head = ("check", "phase", "checked", "failures", "worst margin", "seconds", "result")
        rows = []
        for c in self.checks:
            wm = "-" if not np.isfinite(c.worst_margin) else f"{c.worst_margin:.3e}"
            rows.append((c.name, c.phase, str(c.checked), str(len(c.failures)), wm,
                         f"{c.seconds:.2f}", "ok" if c.passed else "FAIL"))
        widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
                  for i, h in enumerate(head)]
        fmt = "  ".join(f"{{:<{w}}}" for w in widths)
        lines = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
        lines += [fmt.format(*r) for r in rows]
        for c in self.failed:
            lines.append("")
            lines.append(f"{c.name} [{c.phase}]: {len(c.failures)} failing"
                         + (f" (stopped there: {c.checked} of {c.items} items checked)"
                            if c.cut_short else ""))
            for f in c.failures[:max_failures]:
                if f.what == "sample":
                    idx = f"region {f.region} (sample {f.other})"
                else:
                    idx = f"{f.what} {f.region}" + (f" / {f.other}" if f.other >= 0 else "")
                w = "" if f.witness is None else \
                    "  witness [" + ", ".join(f"{v:.10g}" for v in f.witness) + "]"
                lines.append(f"  {idx}: {f.message}{w}")
            if len(c.failures) > max_failures:
                lines.append(f"  ... {len(c.failures) - max_failures} more (see --json)")
        lines.append("")
        lines.append(("PASS" if self.passed else "FAIL") +
                     f": {len(self.checks) - len(self.failed)}/{len(self.checks)} checks passed"
                     f" in {self.seconds:.2f} s"
                     + (" (the float32 tables of pwactl export --float32)"
                        if self.tables == "float32" else "")
                     + ("" if self.passed else
                        "; failed: " + ", ".join(f"{c.name} [{c.phase}]" for c in self.failed)))
        return "\n".join(lines)
