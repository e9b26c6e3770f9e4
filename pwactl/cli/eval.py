"""``pwactl eval OUT.h5 [--phase NAME] --points FILE.csv|-``: the law at given states, as CSV."""

from __future__ import annotations

import csv
import io
import sys

import click
import numpy as np


class _BadInput(click.ClickException):
    """Bad command-line input: one line on stderr, exit 2."""

    exit_code = 2

    def show(self, file=None):
        click.echo(f"pwactl: error: {self.format_message()}", err=True)


def _is_number(token: str) -> bool:
    if "_" in token:  # Python's float() reads 1_0 as 10; a CSV number has no underscore
        return False
    try:
        float(token)
    except ValueError:
        return False
    return True


def _is_header(fields, states) -> bool:
    """A first line is a header when it names exactly the states (even states called
    ``inf`` or ``nan``) or holds no number at all."""
    return sorted(fields) == sorted(states) or not any(_is_number(f) for f in fields)


def read_points(text: str, source: str, states) -> np.ndarray:
    """Parse CSV ``text`` into an (N, n) array of states.

    The first row is a header when none of its fields is a number; it must
    then name every state exactly once (any order, no other columns).
    Without a header every row holds the n states in ``states`` order.
    """
    text = text.removeprefix("\ufeff")  # the byte-order mark spreadsheets write first
    X = _read_plain(text, states)
    if X is not None:
        return X
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(f.strip() for f in r)]
    n = len(states)
    if not rows:
        raise _BadInput(f"{source}: no points (expected CSV rows of {n} numbers: {', '.join(states)})")
    order = list(range(n))
    header = [f.strip() for f in rows[0]]
    if _is_header(header, states):
        unknown = [f for f in header if f not in states]
        missing = [s for s in states if s not in header]
        twice = sorted({f for f in header if header.count(f) > 1})
        if unknown or missing or twice or len(header) != n:
            raise _BadInput(f"{source}: line 1: header must name the states {', '.join(states)} "
                            f"once each (unknown: {', '.join(unknown) or '-'}; "
                            f"missing: {', '.join(missing) or '-'}"
                            + (f"; twice: {', '.join(twice)}" if twice else "") + ")")
        order = [header.index(s) for s in states]
        rows, first_line = rows[1:], 2
    else:
        first_line = 1
    X = np.empty((len(rows), n))
    for i, row in enumerate(rows):
        if len(row) != n:
            raise _BadInput(f"{source}: line {i + first_line}: expected {n} values, got {len(row)}")
        try:
            if any("_" in f for f in row):
                raise ValueError
            X[i] = [float(row[k]) for k in order]
        except ValueError:
            raise _BadInput(f"{source}: line {i + first_line}: not a number in {row!r}") from None
    if not np.all(np.isfinite(X)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(X), axis=1))[0])
        raise _BadInput(f"{source}: line {bad + first_line}: values must be finite")
    return X


def _read_plain(text, states):
    """The states of a CSV without quotes whose every row holds n numbers, under an optional
    first-line header that names each state once, parsed by numpy in one pass; None for
    anything else (:func:`read_points` then reads it field by field, and names the line at
    fault).  A 10^6-state file: 4 s instead of 10."""
    if '"' in text or "_" in text:
        return None
    n = len(states)
    first, _, rest = text.partition("\n")
    header = [f.strip() for f in first.split(",")]
    order = list(range(n))
    if _is_header(header, states):
        if sorted(header) != sorted(states) or len(set(header)) != n:
            return None
        order, text = [header.index(s) for s in states], rest
    if not text.strip():
        return None
    try:
        X = np.loadtxt(io.StringIO(text), delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        return None
    if X.shape[1] != n or not np.all(np.isfinite(X)):
        return None
    return np.ascontiguousarray(X[:, order])


def write_evaluation(out, ctrl, X, res):
    """Write states, inputs (named by ``problem.inputs``), region, layer, phase as CSV; the
    numbers as ``repr`` writes them (the shortest text that reads back to the same double)."""
    prob = ctrl.problem
    w = csv.writer(out, lineterminator="\n")
    w.writerow(list(prob.states) + list(prob.inputs) + ["region", "layer", "phase"])
    quoted = io.StringIO()
    csv.writer(quoted, lineterminator="\n").writerows([[p] for p in ctrl.phase_names])
    names = quoted.getvalue().split("\n")[:-1] + [""]  # index -1: outside every phase
    values = np.hstack([np.atleast_2d(X), np.atleast_2d(res.u)]).astype(np.float64).tolist()
    tails = [f",{r},{k},{names[p]}\n" for r, k, p in zip(
        *(np.asarray(a).reshape(-1).tolist() for a in (res.region, res.layer, res.phase)))]
    out.write("".join(",".join(map(repr, v)) + t for v, t in zip(values, tails)))


@click.command("eval")
@click.argument("result", type=click.Path(dir_okay=False))
@click.option("--phase", "phase", default=None, metavar="NAME",
              help="Evaluate this phase's law (default: the first phase, in spec order, whose law or target "
                   "contains the state).")
@click.option("--points", "points", required=True, metavar="FILE.csv|-",
              help="CSV of states (header of state names, or plain rows of numbers); - reads stdin.")
def command(result, phase, points):
    """Evaluate the explicit law of RESULT at the states in --points; CSV on stdout.

    Columns: the states, the inputs, region (-1 outside), layer (-1 outside),
    phase (empty outside).  Inputs are nan outside the controllable set.

    \b
    Layer 0: a state in the phase's target has layer 0; its inputs are the
    law's where a region holds the state, nan where none does (region -1).
    A state is in a region (or the target) when it is at most CONTAIN_TOL
    (1e-7) outside it in the problem's scaled coordinates (every state axis
    of the phases' X box mapped to [-1, 1]).  The inputs always satisfy the
    input constraints: the law's input, or its projection onto the inputs
    admissible at the state (clipped to the bounds for box inputs).
    """
    from pwactl import load

    ctrl = load(result)
    if phase is not None and phase not in ctrl.laws:
        raise _BadInput(f"--phase: no law for phase {phase!r} in {result}; phases: "
                        f"{', '.join(ctrl.phase_names) or '(none)'}")
    if points == "-":
        text, source = sys.stdin.read(), "<stdin>"
    else:
        try:
            with open(points, encoding="utf-8") as fh:
                text, source = fh.read(), points
        except OSError as exc:
            raise _BadInput(f"--points: cannot read {points}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise _BadInput(f"--points: {points} is not a UTF-8 text file") from None
    X = read_points(text, source, ctrl.problem.states)
    res = ctrl.evaluate(X, phase=phase)
    buf = io.StringIO()
    write_evaluation(buf, ctrl, X, res)
    click.echo(buf.getvalue(), nl=False)
