"""The safe expression evaluator and the linear inequality parser."""

import math

import numpy as np
import pytest

from pwactl.spec.expressions import ExpressionError, affine_form, evaluate
from pwactl.spec.inequalities import parse_inequality

P = {"a": 2.0, "b": 3.0, "alpha": 0.03, "k": 1e4, "J_l": 140.0, "b_l": 5.6, "i": 12.0}
X = ["omega_m", "omega_l", "theta_d", "u"]


@pytest.mark.parametrize("text, value", [
    ("1 + 2*3", 7.0), ("-a**2", -4.0), ("(a + b) / 2", 2.5), ("2**-1", 0.5),
    ("sqrt(16) + exp(0) + log(1)", 5.0), ("sin(pi/2) + cos(0) + tan(0)", 2.0),
    ("+a - -b", 5.0), ("1e3 * alpha", 30.0), (7, 7.0), (2.5, 2.5),
])
def test_evaluate_values(text, value):
    assert evaluate(text, P) == pytest.approx(value)


@pytest.mark.parametrize("text, fragment", [
    ("__import__('os')", "call of '__import__' not allowed"),
    ("__import__('os').system('ls')", "attribute access"),
    ("a.real", "attribute access"),
    ("(1).__class__", "attribute access"),
    ("open('x')", "call of 'open' not allowed"),
    ("abs(-1)", "call of 'abs' not allowed"),
    ("[1, 2][0]", "subscripts"),
    ("lambda: 1", "lambdas"),
    ("9**9**9", "exponent"),
    ("2**65", "exponent"),
    ("10.0**60 * 10.0**60", "magnitude"),
    ("exp(1000)", "cannot be computed"),
    ("log(-1)", "cannot be computed"),
    ("sqrt(-1)", "cannot be computed"),
    ("(-8)**0.5", "not a real number"),
    ("1/0", "division by zero"),
    ("'abc'", "not a number"),
    ("True", "not a number"),
    ("a if b else 1", "conditional"),
    ("[x for x in ()]", "comprehensions"),
    ("sqrt(x=1)", "exactly one positional"),
    ("sqrt(1, 2)", "exactly one positional"),
    ("nope + 1", "unknown name 'nope'"),
    ("1 +", "syntax error"),
    ("", "empty"),
    ("a % b", "not allowed"),
    ("a // b", "not allowed"),
    ("~1", "not allowed"),
    ("1" * 5000, "longer than"),
    ("(" * 300 + "1" + ")" * 300, ""),
])
def test_evaluate_refuses(text, fragment):
    with pytest.raises(ExpressionError) as exc:
        evaluate(text, P)
    assert fragment in str(exc.value)


def test_evaluate_never_runs_code(tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ExpressionError):
        evaluate(f"__import__('pathlib').Path('{marker}').touch()", P)
    assert not marker.exists()


def test_evaluate_refuses_bool_and_huge_literals():
    with pytest.raises(ExpressionError):
        evaluate(True, P)
    with pytest.raises(ExpressionError):
        evaluate(10 ** 400, P)
    with pytest.raises(ExpressionError):
        evaluate(math.inf, P)


def test_affine_form_products_and_quotients():
    c, d = affine_form("b_l/J_l*omega_l - k/J_l*theta_d + 2", X, P)
    assert np.allclose(c, [0, 5.6 / 140, -1e4 / 140, 0])
    assert d == pytest.approx(2.0)
    c, d = affine_form("(omega_m/i - omega_l) * 3 - (a*u)/b", X, P)
    assert np.allclose(c, [3 / 12, -3, 0, -2 / 3]) and d == 0.0
    c, d = affine_form("theta_d**1", X, P)
    assert np.allclose(c, [0, 0, 1, 0])


@pytest.mark.parametrize("text, fragment", [
    ("omega_m*theta_d", "non-linear term 'omega_m*theta_d'"),
    ("omega_m/theta_d", "division by"),
    ("(omega_m + 1)*(omega_l - 1)", "non-linear"),
    ("theta_d**2", "non-linear"),
    ("2**theta_d", "exponent depends"),
    ("sin(theta_d)", "non-linear"),
])
def test_affine_form_refuses_nonlinear(text, fragment):
    with pytest.raises(ExpressionError) as exc:
        affine_form(text, X, P)
    assert fragment in str(exc.value)


def test_inequality_simple_and_reversed():
    G, h = parse_inequality("theta_d >= alpha", X, P)
    assert np.allclose(G, [[0, 0, -1, 0]]) and np.allclose(h, [-0.03])
    G, h = parse_inequality("alpha <= theta_d", X, P)
    assert np.allclose(G, [[0, 0, -1, 0]]) and np.allclose(h, [-0.03])
    G, h = parse_inequality("omega_m/i - omega_l <= 0.5", X, P)
    assert np.allclose(G, [[1 / 12, -1, 0, 0]]) and np.allclose(h, [0.5])


def test_inequality_chained_and_mixed():
    G, h = parse_inequality("-alpha <= theta_d <= alpha", X, P)
    assert np.allclose(G, [[0, 0, -1, 0], [0, 0, 1, 0]]) and np.allclose(h, [0.03, 0.03])
    G, h = parse_inequality("b_l/J_l*omega_l - k/J_l*theta_d <= -a - k*alpha/J_l", X, P)
    assert np.allclose(G, [[0, 5.6 / 140, -1e4 / 140, 0]])
    assert np.allclose(h, [-2 - 1e4 * 0.03 / 140])
    G, h = parse_inequality("u + 2*theta_d < 1 + omega_m - 1", X, P)  # strict read as <=
    assert np.allclose(G, [[-1, 0, 2, 1]]) and np.allclose(h, [1.0 - 1.0])


def test_inequality_rows_hold_on_sampled_points():
    rng = np.random.default_rng(0)
    G, h = parse_inequality("-1 <= 2*omega_m - theta_d/4 + u <= 3", X, P)
    for v in rng.uniform(-3, 3, size=(200, 4)):
        expr = 2 * v[0] - v[2] / 4 + v[3]
        assert bool(np.all(G @ v <= h)) == (-1 <= expr <= 3)


@pytest.mark.parametrize("text, fragment", [
    ("theta_d", "not an inequality"),
    ("theta_d == 0", "equalities are not allowed"),
    ("theta_d != 0", "not allowed"),
    ("1 <= 2", "involves none of the variables"),
    ("theta * 2 <= 1", "unknown name 'theta'"),
    ("omega_m*omega_l <= 1", "non-linear"),
    ("theta_d <= alpha.real", "attribute access"),
])
def test_inequality_refusals(text, fragment):
    with pytest.raises(ExpressionError) as exc:
        parse_inequality(text, X, P)
    assert fragment in str(exc.value)
