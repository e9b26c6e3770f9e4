"""Spec compilation and validation on small hand-written specs (tmp_path files)."""

import numpy as np
import pytest

import pwactl
from pwactl.errors import SpecError

BASE = '''
[parameters]
g = 0.5
h = "2*g"

[system]
states = ["x1", {{ name = "x2", unit = "m" }}]
inputs = ["u"]
sample_time = 0.1
discretization = "{disc}"

{modes}

[constraints]
states = {{ x1 = [-10, 10], x2 = [-10, 10] }}
inputs = {{ u = [-1, 1] }}
{mixed}

[phases.steer]
{phase}
target = {target}

[phases.steer.cost]
{cost}

[phases.steer.stop]
{stop}
{extra}
'''

TWO_MODES = '''
[modes.left]
A = [[0.5, 0], [0, "g"]]
B = [0, 1]
domain = ["x1 <= 0"]

[modes.right]
A = [[0.5, 0], [0, 0.5]]
B = [0, 1]
f = [0, "h"]
domain = ["x1 >= 0"]
'''


def make(tmp_path, **kw):
    args = dict(disc="discrete", modes=TWO_MODES, mixed="", phase="",
                target='["-1 <= x1 <= 1", "-1 <= x2 <= 1"]', cost="Q = [1, 1]\nR = 1",
                stop="max_steps = 5", extra="")
    args.update(kw)
    p = tmp_path / "spec.toml"
    p.write_text(BASE.format(**args))
    return p


def load(tmp_path, **kw):
    return pwactl.load_spec(make(tmp_path, **kw))


def err(tmp_path, **kw):
    with pytest.raises(SpecError) as exc:
        load(tmp_path, **kw)
    return exc.value


def test_basic_compile(tmp_path):
    p = load(tmp_path)
    assert p.states == ("x1", "x2") and p.units == {"x2": "m"}
    assert p.parameters == {"g": 0.5, "h": 1.0}
    left, right = p.modes
    assert np.allclose(left.A, [[0.5, 0], [0, 0.5]]) and np.allclose(right.f, [0, 1.0])
    assert left.Ac is None and p.discretization == "discrete"
    ph = p.phases[0]
    assert ph.modes == ("left", "right")  # default: all modes
    assert ph.constraints.dim == 3 and ph.X.dim == 2 and ph.U.dim == 1
    assert np.allclose(ph.cost.P, ph.cost.Q)  # P defaults to Q
    assert np.allclose(ph.cost.x_ref, 0, atol=1e-9)  # Chebyshev centre of the target box
    assert np.allclose(ph.cost.u_ref, 0)
    assert ph.stop.until_converged and ph.stop.max_steps == 5
    assert p.simulation is None


def test_zoh_discretization_keeps_continuous_model(tmp_path):
    p = load(tmp_path, disc="zoh")
    right = p.mode("right")
    assert np.allclose(right.Ac, [[0.5, 0], [0, 0.5]])
    from scipy.linalg import expm
    assert np.allclose(right.A, expm(right.Ac * 0.1))
    # affine term: int_0^T e^{0.5 s} ds * 1 for the second state
    assert right.f[1] == pytest.approx((np.exp(0.05) - 1) / 0.5)


def test_mixed_rows_go_to_joint_only(tmp_path):
    p = load(tmp_path, mixed='mixed = ["x1 + u <= 5", "x2 <= 9", "u >= -0.5"]',
             phase='constraints = ["x1 >= -8"]')
    ph = p.phases[0]
    assert ph.constraints.n_rows == 4 + 2 + 3 + 1
    assert ph.X.n_rows == 4 + 1 + 1 and ph.U.n_rows == 3
    assert not ph.X.contains_point([-9, 0]) and ph.X.contains_point([-8, 9])
    assert not ph.U.contains_point([-0.6]) and ph.U.contains_point([-0.5])
    assert not ph.constraints.contains_point([5, 0, 0.5])


def test_shared_boundaries_are_not_overlaps(tmp_path):
    load(tmp_path)  # x1 <= 0 and x1 >= 0 share x1 = 0 only


def test_overlap_witness_is_in_both_domains(tmp_path):
    modes = TWO_MODES.replace('domain = ["x1 >= 0"]', 'domain = ["x1 + x2 >= -1"]')
    e = err(tmp_path, modes=modes)
    assert e.key == "modes.right.domain" and "overlaps" in e.message
    x = [float(v) for v in e.message.split("x1=")[1].split(", x2=")[0:1]]
    x2 = float(e.message.split("x2=")[1].rstrip(")"))
    assert x[0] <= 0 and x[0] + x2 >= -1


def test_hole_witness_is_in_no_domain(tmp_path):
    modes = TWO_MODES.replace('domain = ["x1 <= 0"]', 'domain = ["x1 <= 0", "x2 <= 3"]')
    e = err(tmp_path, modes=modes)
    assert e.key == "modes" and "hole" in e.message
    x1 = float(e.message.split("x1=")[1].split(",")[0])
    x2 = float(e.message.split("x2=")[1].split(")")[0])
    assert x1 < 0 and x2 > 3  # outside left (x2 <= 3) and outside right (x1 >= 0)


def test_phase_modes_must_cover_phase_states(tmp_path):
    e = err(tmp_path, phase='modes = ["left"]')
    assert e.key == "phases.steer.modes" and "hole" in e.message
    p = load(tmp_path, phase='modes = ["left"]\nconstraints = ["x1 <= 0"]',
             target='["-1 <= x1 <= 0", "-1 <= x2 <= 1"]')
    assert p.phases[0].modes == ("left",)


def test_mode_that_never_applies(tmp_path):
    e = err(tmp_path, phase='modes = ["left", "right"]\nconstraints = ["x1 <= -1"]',
            target='["-2 <= x1 <= -1", "-1 <= x2 <= 1"]')
    assert e.key == "phases.steer.modes" and "never applies" in e.message


def test_target_is_intersected_with_phase_states(tmp_path):
    p = load(tmp_path, target='["x1 >= 9"]')  # unbounded alone, bounded with X
    t = p.phases[0].target
    assert t.contains_point([9.5, -10]) and not t.contains_point([9.5, 10.5])
    assert t.contains_point(p.phases[0].cost.x_ref)


def test_target_with_input_refused(tmp_path):
    e = err(tmp_path, target='["x1 + u <= 1", "x1 >= -1"]')
    assert e.key == "phases.steer.target[0]" and "is an input" in e.message


def test_weight_forms(tmp_path):
    p = load(tmp_path, cost='Q = { "x1 - 2*x2" = 3.0, x2 = 1 }\nR = [[2]]\nP = [[2, 1], [1, 2]]')
    c = np.array([1.0, -2.0])
    assert np.allclose(p.phases[0].cost.Q, 3 * np.outer(c, c) + np.diag([0, 1]))
    assert np.allclose(p.phases[0].cost.P, [[2, 1], [1, 2]])
    assert np.allclose(load(tmp_path, cost="Q = 2\nR = 1").phases[0].cost.Q, 2 * np.eye(2))


@pytest.mark.parametrize("cost, key, fragment", [
    ("Q = [1, 1]\nR = 0", "phases.steer.cost.R", "positive definite"),
    ("Q = [[1, 2], [0, 1]]\nR = 1", "phases.steer.cost.Q", "symmetric"),
    ("Q = [1, -1]\nR = 1", "phases.steer.cost.Q", "semidefinite"),
    ("Q = [1, 1, 1]\nR = 1", "phases.steer.cost.Q", "expected 2 entries"),
    ("Q = { \"x1*x2\" = 1 }\nR = 1", "phases.steer.cost.Q.x1*x2", "non-linear"),
    ("Q = { \"x1 + 1\" = 1 }\nR = 1", "phases.steer.cost.Q.x1 + 1", "no constant"),
    ("R = 1", "phases.steer.cost", "missing required key 'Q'"),
    ("Q = [1, 1]\nR = 1\nx_ref = [0]", "phases.steer.cost.x_ref", "expected 2 entries"),
])
def test_cost_errors(tmp_path, cost, key, fragment):
    e = err(tmp_path, cost=cost)
    assert e.key == key and fragment in e.message


@pytest.mark.parametrize("stop, key, fragment", [
    ("max_steps = 0", "phases.steer.stop.max_steps", "integer >= 1"),
    ("max_steps = 2.5", "phases.steer.stop.max_steps", "integer"),
    ("time_limit = -1", "phases.steer.stop.time_limit", "> 0"),
    ("until_converged = false", "phases.steer.stop", "no stop rule"),
    ('until_covers = { phase = "other" }', "phases.steer.stop.until_covers.phase",
     "unknown phase 'other'"),
    ("until_covers = { points = [[20, 0]] }", "phases.steer.stop.until_covers.points[0]",
     "outside"),
    ("until_covers = { box = { x1 = [0, 11] } }", "phases.steer.stop.until_covers", "not inside"),
    ("until_covers = { box = { x3 = [0, 1] } }", "phases.steer.stop.until_covers.box.x3",
     "unknown state"),
    ("until_covers = { points = [[1, 2]], box = { x1 = [0, 1] } }",
     "phases.steer.stop.until_covers", "exactly one"),
    ('until_covers = { points = ["simulation.x0"] }', "phases.steer.stop.until_covers.points",
     "no [simulation]"),
])
def test_stop_errors(tmp_path, stop, key, fragment):
    e = err(tmp_path, stop=stop)
    assert e.key == key and fragment in e.message


def test_cover_sets(tmp_path):
    p = load(tmp_path, stop="until_covers = { box = { x1 = [-2, 2], x2 = [-3, 3] } }")
    box = p.phases[0].stop.until_covers.box
    assert box.contains_point([2, -3]) and not box.contains_point([2.1, 0])
    sim = '[simulation]\nduration = 1\ninitial_state = { kind = "given", x0 = { x1 = 1, x2 = -2 } }'
    p = load(tmp_path, stop='until_covers = { points = [[0, 1], "simulation.x0"] }', extra=sim)
    assert np.allclose(p.phases[0].stop.until_covers.points, [[0, 1], [1, -2]])


def test_two_phases_and_cycles(tmp_path):
    second = ('[phases.back]\ntarget = ["x1 >= 5"]\nhands_over_to = "steer"\n'
              '[phases.back.cost]\nQ = 1\nR = 1\n[phases.back.stop]\nmax_steps = 3\n'
              '[phases.back.stop.until_covers]\nphase = "steer"\n')
    p = load(tmp_path, extra=second)
    assert [ph.name for ph in p.phases] == ["steer", "back"]
    assert p.phase("back").hands_over_to == "steer"
    e = err(tmp_path, extra=second, phase='hands_over_to = "back"')
    assert "cycle" in e.message
    e = err(tmp_path, phase='hands_over_to = "steer"')
    assert "itself" in e.message


QS_MODES = '''
[modes.only]
A = [[-1, 1], [0, -2]]
B = [0, 2]
f = [0.5, 0]
'''


def test_quasi_steady_solves_linear_conditions(tmp_path):
    sim = ('[simulation]\nduration = 2\n[simulation.initial_state]\nkind = "quasi_steady"\n'
           'mode = "only"\nfix = { u = 0.5 }\nsteady = ["x1", "x2"]\n'
           '[simulation.setpoints]\nr = "2*h"\n[simulation.lq]\nQ = [1, 0]\nR = 1\nQi = 3\n'
           '[simulation.options]\nfoo = "g*4"\nbar = { baz = [1, "h"] }\nflag = true\n')
    p = load(tmp_path, disc="zoh", modes=QS_MODES, extra=sim)
    s = p.simulation
    m = p.mode("only")
    z = np.concatenate([s.x0, s.u0])
    assert np.allclose(m.Ac @ s.x0 + m.Bc @ s.u0 + m.fc, 0, atol=1e-12)
    assert s.u0[0] == 0.5 and z.shape == (3,)
    assert s.setpoints == {"r": 2.0} and s.lq_Qi == 3.0 and np.allclose(s.lq_Q, np.diag([1, 0]))
    assert s.options == {"foo": 2.0, "bar": {"baz": [1.0, 1.0]}, "flag": True}
    # the same condition on a discrete model means x+ = x in those directions
    no_lq = sim.replace('[simulation.lq]\nQ = [1, 0]\nR = 1\nQi = 3\n', "")
    p = load(tmp_path, disc="discrete", modes=QS_MODES.replace("-1, 1", "0.5, 0.1")
             .replace("0, -2", "0, 0.5"), extra=no_lq)
    s, m = p.simulation, p.mode("only")
    assert np.allclose(m.A @ s.x0 + m.B @ s.u0 + m.f, s.x0)


@pytest.mark.parametrize("body, key, fragment", [
    ('mode = "only"\nfix = { u = 0.5 }\nsteady = ["x1"]', "simulation.initial_state",
     "2 unknowns but 1 steady"),
    ('mode = "only"\nfix = { u = 0.5 }\nsteady = ["x1", "2*x1"]', "simulation.initial_state",
     "singular"),
    ('mode = "nope"\nfix = { u = 0.5 }\nsteady = ["x1", "x2"]', "simulation.initial_state.mode",
     "unknown mode"),
    ('mode = "only"\nfix = { y = 0.5 }\nsteady = ["x1", "x2"]',
     "simulation.initial_state.fix.y", "unknown state or input"),
    ('mode = "only"\nfix = { u = 0.5 }\nsteady = ["x1", "u"]',
     "simulation.initial_state.steady[1]", "over the states"),
    ('mode = "only"\nfix = { u = 30 }\nsteady = ["x1", "x2"]', "simulation.initial_state",
     "violates the state constraints"),
])
def test_quasi_steady_errors(tmp_path, body, key, fragment):
    sim = f'[simulation]\nduration = 2\n[simulation.initial_state]\nkind = "quasi_steady"\n{body}\n'
    e = err(tmp_path, disc="zoh", modes=QS_MODES, extra=sim)
    assert e.key == key and fragment in e.message


def test_quasi_steady_outside_its_mode_domain(tmp_path):
    sim = ('[simulation]\nduration = 2\n[simulation.initial_state]\nkind = "quasi_steady"\n'
           'mode = "left"\nfix = { u = 0.5, x1 = 0.5 }\nsteady = ["x2"]\n')
    e = err(tmp_path, extra=sim)
    assert "outside mode 'left'" in e.message


@pytest.mark.parametrize("params, key, fragment", [
    ('a = "b"\nb = 1', "parameters.a", "unknown name 'b'"),
    ('sqrt = 1', "parameters.sqrt", "invalid parameter name"),
    ('x1 = 1', "system.states[0]", "already used"),
])
def test_parameter_errors(tmp_path, params, key, fragment):
    p = make(tmp_path)
    p.write_text(p.read_text().replace('g = 0.5\nh = "2*g"', f'g = 0.5\nh = "2*g"\n{params}'))
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(p)
    assert exc.value.key == key and fragment in exc.value.message


def test_line_numbers_point_at_the_key(tmp_path):
    p = make(tmp_path, stop="max_steps = 5\nuntil_covers = { box = { x1 = [0, 11] } }")
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(p)
    lines = p.read_text().splitlines()
    assert "until_covers" in lines[exc.value.line - 1]
    p = make(tmp_path, modes=TWO_MODES.replace('[0, "g"]]', '[0, "g",\n     1]]'))
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(p)
    assert exc.value.key == "modes.left.A[1]"
    assert p.read_text().splitlines()[exc.value.line - 1].startswith("A = ")
    # a matrix row that looks like a table header does not confuse the scanner
    p = make(tmp_path, modes=TWO_MODES.replace('A = [[0.5, 0], [0, 0.5]]',
                                               'A = [[0.5, 0],\n[0, 0.5]]')
             .replace('"x1 >= 0"', '"y >= 0"'))
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(p)
    assert exc.value.key == "modes.right.domain[0]"
    assert '"y >= 0"' in p.read_text().splitlines()[exc.value.line - 1]
