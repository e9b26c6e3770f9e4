"""``pwactl eval``'s CSV: the one-pass numpy reader agrees with the field-by-field one, and
the writer writes every number as ``repr`` does."""

import csv
import io
from types import SimpleNamespace

import numpy as np
import pytest

import pwactl.cli.eval as ev

STATES = ["a", "b", "c"]
CASES = ["1,2,3\n4,5,6\n", "a,b,c\n1,2,3\n", "c,a,b\n1,2,3\r\n4,5,6\r\n", "1,2,3\n\n4,5,6",
         " 1 , 2 ,3\n", "1,2\n", "1,2,3,4\n", "a,b\n1,2\n", "a,b,b\n1,2,3", "nan,1,2\n",
         "1,2,inf\n", "1_0,2,3\n", "a,b,c\n", "", "\n\n", "1,2,3\n,,\n4,5,6\n", "x,y,z\n1,2,3",
         "1e5,-2.5E-3,+3\n", '"1",2,3\n', "a,b,c\n1,2,3\n1,2\n", "1,2,3\n#4,5,6\n",
         "1,2,3\n4;5;6\n", "infinity,1,2\n", "1,2,0x3\n", "\t1,2,3\n", "1, 2, 3 \n",
         "\ufeffb,c,a\n1,2,3\n", "a,b,c\n\n\n7,8,9\n"]


def _outcome(read, text):
    try:
        return "ok", read(text, "f.csv", STATES)
    except ev._BadInput as exc:
        return "error", exc.format_message()


def _field_by_field(text, source, states):
    saved = ev._read_plain
    ev._read_plain = lambda *_: None
    try:
        return ev.read_points(text, source, states)
    finally:
        ev._read_plain = saved


@pytest.mark.parametrize("text", CASES)
def test_one_pass_reader_agrees_with_the_field_by_field_one(text):
    fast, slow = _outcome(ev.read_points, text), _outcome(_field_by_field, text)
    assert fast[0] == slow[0]
    if fast[0] == "ok":
        assert fast[1].dtype == np.float64 and np.array_equal(fast[1], slow[1])
    else:
        assert fast[1] == slow[1]


@pytest.mark.parametrize("text,ok", [("1_0,2,3\n", False), ("a,b,c\n1,2,3_0\n", False),
                                     ("1.5,2,3\n", True)])
def test_numbers_have_no_underscore(text, ok):
    kind, value = _outcome(ev.read_points, text)
    assert (kind == "ok") == ok
    if not ok:
        assert "not a number" in value


def test_a_header_may_name_states_called_inf_and_nan():
    X = ev.read_points("nan,inf\n0.5,0.25\n", "f.csv", ["inf", "nan"])
    assert X.tolist() == [[0.25, 0.5]]


def test_writer_writes_repr_and_quotes_phase_names():
    rng = np.random.default_rng(0)
    N = 2000
    X = rng.standard_normal((N, 3)) * 10.0 ** rng.integers(-12, 18, (N, 3))
    X[0] = [-0.0, 0.1, 1e16]
    u = rng.standard_normal((N, 1))
    u[rng.random(N) < 0.3] = np.nan
    ctrl = SimpleNamespace(problem=SimpleNamespace(states=STATES, inputs=["u"]),
                           phase_names=("p,1", "two"))
    res = SimpleNamespace(u=u, region=rng.integers(-1, 50, N), layer=rng.integers(-1, 20, N),
                          phase=rng.integers(-1, 2, N))
    out = io.StringIO()
    ev.write_evaluation(out, ctrl, X, res)
    rows = list(csv.reader(io.StringIO(out.getvalue())))
    assert rows[0] == STATES + ["u", "region", "layer", "phase"] and len(rows) == N + 1
    for i, row in enumerate(rows[1:]):
        assert row[:4] == [repr(float(v)) for v in X[i]] + [repr(float(u[i, 0]))]
        assert row[4:6] == [str(res.region[i]), str(res.layer[i])]
        assert row[6] == ("", "p,1", "two")[res.phase[i] + 1]
