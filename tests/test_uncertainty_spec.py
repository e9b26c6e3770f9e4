"""The [uncertainty] spec tables: resolution per phase, refusals with key paths, the CLI."""

from pathlib import Path

import numpy as np
import pytest

import pwactl
from pwactl.cli import main
from pwactl.errors import SpecError
from pwactl.model import zoh_discretize

ROOT = Path(__file__).resolve().parent.parent
TOY = ROOT / "tests" / "specs" / "uncert_toy.toml"


def toy_with(tmp_path, old, new, count=1):
    """The toy spec with ``old`` replaced by ``new`` (which must occur)."""
    text = TOY.read_text()
    assert old in text
    p = tmp_path / "spec.toml"
    p.write_text(text.replace(old, new, count))
    return p


GLOBAL = 'parameters = { mass = ["0.8*mass", "1.25*mass"], k = ["0.7*k", "1.3*k"] }'


def spec_error(path):
    with pytest.raises(SpecError) as exc:
        pwactl.load_spec(path)
    return exc.value, str(exc.value)


def test_global_and_phase_tables_resolve_per_phase():
    pb = pwactl.load_spec(TOY)
    home, hold = pb.phase("home").uncertainty, pb.phase("hold").uncertainty
    assert home.parameters == {"mass": (0.8, 1.25), "k": pytest.approx((1.4, 2.6))}
    assert np.allclose(home.disturbance_lo, [0, -0.01]) and np.allclose(home.disturbance_hi,
                                                                         [0, 0.02])
    # the phase's own table replaces the global one whole: no mass, no disturbance
    assert hold.parameters == {"k": pytest.approx((1.8, 2.2))}
    assert not np.any(hold.disturbance_lo) and not np.any(hold.disturbance_hi)
    assert [len(v) for v in home.vertex_models] == [4, 4]
    assert [len(v) for v in hold.vertex_models] == [2, 2]
    assert np.allclose(home.w_lo, home.disturbance_lo + home.gap_lo)
    assert np.allclose(home.w_hi, home.disturbance_hi + home.gap_hi)
    assert np.all(home.gap_lo <= 0) and np.all(home.gap_hi >= 0) and np.any(home.gap_hi > 0)


def test_nominal_spec_and_empty_phase_table_give_none(tmp_path):
    assert all(ph.uncertainty is None for ph in pwactl.load_spec(ROOT / "specs/powertrain.toml")
               .phases)
    p = toy_with(tmp_path, '[phases.hold.uncertainty]\nparameters = { k = ["0.9*k", "1.1*k"] }',
                 "[phases.hold.uncertainty]")
    pb = pwactl.load_spec(p)
    assert pb.phase("hold").uncertainty is None and pb.phase("home").uncertainty is not None
    # the nominal arrays are untouched by the uncertainty tables
    nominal = pwactl.load_spec(toy_with(tmp_path, GLOBAL, "parameters = {}"))
    for a, b in zip(pb.modes, nominal.modes):
        assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B) and np.array_equal(a.f, b.f)
    assert np.array_equal(pb.phase("home").target.A, nominal.phase("home").target.A)


def test_disturbance_only_keeps_the_nominal_model(tmp_path):
    pb = pwactl.load_spec(toy_with(tmp_path, GLOBAL, "parameters = {}"))
    unc = pb.phase("home").uncertainty
    assert unc.parameters == {}
    for md, models in zip(pb.modes, unc.vertex_models):
        (A, B, f), = models
        assert np.array_equal(A, md.A) and np.array_equal(B, md.B) and np.array_equal(f, md.f)
    assert not np.any(unc.gap_lo) and not np.any(unc.gap_hi) and unc.gap_levels == ()
    assert np.allclose(unc.w_hi, [0, 0.02])


def test_derived_parameters_follow_the_vertex(tmp_path):
    """k_stiff = 3*k is re-derived at each vertex: the stiff mode's vertex models are the
    ZOH of -3k/mass, not of the nominal k_stiff."""
    unc = pwactl.load_spec(TOY).phase("home").uncertainty
    stiff = unc.vertex_models[1]
    for v, (mass, k) in enumerate([(0.8, 1.4), (1.25, 1.4), (0.8, 2.6), (1.25, 2.6)]):
        Ac = np.array([[0, 1], [-3 * k / mass, -0.5 / mass]])
        A, B, f = zoh_discretize(Ac, np.array([[0], [1 / mass]]), np.array([0, 0.2 / mass]), 0.1)
        assert np.allclose(stiff[v][0], A, rtol=0, atol=1e-14)
        assert np.allclose(stiff[v][2], f, rtol=0, atol=1e-14)


def test_mode_no_parameter_touches_keeps_one_model(tmp_path):
    p = toy_with(tmp_path, 'A = [[0, 1], ["-k_stiff/mass", "-c/mass"]]\nB = [0, "1/mass"]\n'
                 'f = [0, "push/mass"]', 'A = [[0, 1], [-6, -0.5]]\nB = [0, 1]\nf = [0, 0.2]')
    pb = pwactl.load_spec(p)
    unc = pb.phase("home").uncertainty
    assert len(unc.vertex_models[0]) == 4 and len(unc.vertex_models[1]) == 1
    assert np.array_equal(unc.vertex_models[1][0][0], pb.mode("stiff").A)


@pytest.mark.parametrize("old,new,key,words", [
    (GLOBAL, 'parameters = { mas = [1, 2] }', "uncertainty.parameters.mas",
     "unknown parameter 'mas'"),
    (GLOBAL, 'parameters = { mass = ["1.1*mass", "1.25*mass"] }', "uncertainty.parameters.mass",
     "lower <= nominal <= upper"),
    (GLOBAL, 'parameters = { mass = [2, 1] }', "uncertainty.parameters.mass",
     "lower bound 2 exceeds upper bound 1"),
    (GLOBAL, 'parameters = { mass = [1, 1] }', "uncertainty.parameters.mass", "single value"),
    (GLOBAL, 'parameters = { mass = "0.8*mass" }', "uncertainty.parameters.mass",
     "expected [lower, upper]"),
    (GLOBAL, 'parameters = { mass = ["0.8*mass", "1.2*mas"] }',
     "uncertainty.parameters.mass[1]", "unknown name 'mas'"),
    (GLOBAL, 'parameters = { edge = [-0.1, 0.1] }', "uncertainty.parameters.edge",
     "modes.soft.domain[0]"),
    (GLOBAL, 'parameters = { push = [0.1, 0.3] }\nfoo = 1', "uncertainty.foo", "unknown key"),
    ("disturbance = { x2 = [-0.01, 0.02] }", "disturbance = { x3 = [-1, 1] }",
     "uncertainty.disturbance.x3", "unknown state 'x3'"),
    ("disturbance = { x2 = [-0.01, 0.02] }", "disturbance = { x1 = [0.1, 1] }",
     "uncertainty.disturbance.x1", "lower <= 0 <= upper"),
    ('parameters = { k = ["0.9*k", "1.1*k"] }', 'parameters = { c = [0.5, 0.5] }',
     "phases.hold.uncertainty.parameters.c", "single value"),
])
def test_refusals_name_the_key(tmp_path, old, new, key, words):
    err, text = spec_error(toy_with(tmp_path, old, new))
    assert err.key == key, text
    assert words in text


def test_domain_parameter_refused_through_a_derived_one(tmp_path):
    p = toy_with(tmp_path, 'edge = 0.0', 'e0 = 0.0\nedge = "2*e0"')
    p.write_text(p.read_text().replace(GLOBAL, 'parameters = { e0 = [-0.1, 0.1] }'))
    err, text = spec_error(p)
    assert err.key == "uncertainty.parameters.e0"
    assert "modes.soft.domain[0] (through edge)" in text


def test_parameter_outside_the_dynamics_refused(tmp_path):
    p = toy_with(tmp_path, 'push = 0.2', 'push = 0.2\nunused = 1.0')
    p.write_text(p.read_text().replace(GLOBAL, 'parameters = { unused = [0.5, 2] }'))
    err, text = spec_error(p)
    assert err.key == "uncertainty.parameters.unused" and "enters no mode's A, B or f" in text


def test_uncertain_sample_time_refused(tmp_path):
    p = toy_with(tmp_path, "sample_time = 0.1", 'sample_time = "0.05*mass"')
    err, text = spec_error(p)
    assert err.key == "uncertainty.parameters.mass" and "sample time" in text


def test_cli_check_exits_2_with_one_line(tmp_path, runner):
    p = toy_with(tmp_path, GLOBAL, 'parameters = { edge = [-0.1, 0.1] }')
    res = runner.invoke(main, ["check", str(p)])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    err = (res.stderr if hasattr(res, "stderr") else res.output).strip().splitlines()
    assert len(err) == 1 and "uncertainty.parameters.edge" in err[0] and str(p) in err[0]


# -- input delay ---------------------------------------------------------------------------
def delayed(tmp_path, d, extra=""):
    return toy_with(tmp_path, 'discretization = "zoh"\n',
                    f'discretization = "zoh"\ninput_delay = {d}\n{extra}')


@pytest.mark.parametrize("d", [1, 3])
def test_delay_trajectory_equals_the_delayed_plant(tmp_path, d):
    """The augmented discrete model's trajectory equals the original model fed the
    inputs d samples late (the buffer starting at the inputs applied before t = 0)."""
    nominal = pwactl.load_spec(TOY)
    pb = pwactl.load_spec(delayed(tmp_path, d))
    assert pb.input_delay == d and pb.n == 2 + d and pb.n_plant == 2
    assert pb.states[2:] == tuple(f"u_delay{j}" for j in range(1, d + 1))
    rng = np.random.default_rng(d)
    before = rng.uniform(-1, 1, d)          # u_{-1}, ..., u_{-d}
    inputs = rng.uniform(-1, 1, 12)
    x = np.array([-0.5, 0.3])
    xi = np.r_[x, before]
    applied = list(before[::-1]) + list(inputs)   # u_{-d}, ..., u_{-1}, u_0, ...
    for k, u in enumerate(inputs):
        md_nom = nominal.modes[0 if x[0] <= 0 else 1]
        md_aug = pb.modes[0 if xi[0] <= 0 else 1]
        x = md_nom.A @ x + md_nom.B[:, 0] * applied[k] + md_nom.f
        xi = md_aug.A @ xi + md_aug.B[:, 0] * u + md_aug.f
        assert np.allclose(xi[:2], x, atol=1e-12)
        assert np.allclose(xi[2:], applied[k + 1:k + 1 + d][::-1])


def test_delay_extends_sets_costs_and_uncertainty(tmp_path):
    nominal = pwactl.load_spec(TOY)
    pb = pwactl.load_spec(delayed(tmp_path, 2))
    ph, ph0 = pb.phase("home"), nominal.phase("home")
    # the buffer is free within U in X, the joint set and the target; zero weight
    for b in (-1.0, 1.0):
        assert ph.X.contains_point([0.1, 0.1, b, -b]) and not ph.X.contains_point([0, 0, 1.2, 0])
        assert ph.target.contains_point([0.1, 0.1, b, b])
        assert ph.constraints.contains_point([0.1, 0.1, b, -b, 0.5])
    assert np.array_equal(ph.cost.Q[:2, :2], ph0.cost.Q) and not np.any(ph.cost.Q[2:])
    unc, unc0 = ph.uncertainty, ph0.uncertainty
    assert np.array_equal(unc.w_hi[:2], unc0.w_hi) and not np.any(unc.w_hi[2:])
    A, B, f = unc.vertex_models[1][3]
    A0, B0, f0 = unc0.vertex_models[1][3]
    assert np.array_equal(A[:2, :2], A0) and np.array_equal(A[:2, 3:], B0)
    assert np.array_equal(B[2:3], [[1.0]]) and np.array_equal(f[:2], f0)
    assert all(md.Ac is None for md in pb.modes)


def test_delay_refusals(tmp_path):
    err, text = spec_error(delayed(tmp_path, -1))
    assert err.key == "system.input_delay" and "integer >= 0" in text
    p = toy_with(tmp_path, 'push = 0.2', 'push = 0.2\nu_delay1 = 1')
    p.write_text(p.read_text().replace('discretization = "zoh"\n',
                                       'discretization = "zoh"\ninput_delay = 1\n'))
    err, text = spec_error(p)
    assert err.key == "system.input_delay" and "u_delay1" in text


def test_delay_round_trips_in_the_result_file(tmp_path):
    from pwactl.store import read_result, write_result

    pb = pwactl.load_spec(delayed(tmp_path, 1))
    write_result(tmp_path / "d.h5", pwactl.synthesize(pb, max_steps=1, workers=1), {})
    back = read_result(tmp_path / "d.h5").problem
    assert back.input_delay == 1 and back.states == pb.states
    assert np.array_equal(back.modes[1].A, pb.modes[1].A)
    assert np.array_equal(back.phases[0].uncertainty.vertex_models[1][2][0],
                          pb.phases[0].uncertainty.vertex_models[1][2][0])


def test_closed_loop_feeds_the_delay_buffer(tmp_path):
    """run_closed_loop(feed_delay=d) on the delay-free plant with d samples of plant delay
    gives the policy exactly the augmented model's state (plant state + last d commands)."""
    from pwactl.sim.closed_loop import run_closed_loop
    from pwactl.sim.plant import DiscretePlant

    d = 2
    nominal, pb = pwactl.load_spec(TOY), pwactl.load_spec(delayed(tmp_path, d))
    seen = []
    rng = np.random.default_rng(7)
    commands = rng.uniform(-1, 1, 8)

    def policy(t, xi):
        seen.append(np.array(xi))
        return commands[len(seen) - 1:len(seen)]

    u_before = np.array([0.3])
    run_closed_loop(DiscretePlant(nominal), policy, np.array([-0.4, 0.2]), 0.8, 0.1, u_before,
                    input_delay=d, feed_delay=d)
    xi = np.r_[-0.4, 0.2, 0.3, 0.3]
    for k, u in enumerate(commands):
        assert np.allclose(seen[k], xi, atol=1e-12)
        md = pb.modes[0 if xi[0] <= 0 else 1]
        xi = md.A @ xi + md.B[:, 0] * u + md.f


def test_bundled_robust_powertrain_compiles():
    """specs/powertrain_robust.toml: J_l -+20 % as invJ_l and k -+5 %, four vertex models per
    mode (invJ_l enters every mode), a ZOH gap far below the nominal spec's margin once scaled."""
    from pathlib import Path

    import pwactl
    from pwactl.scaling import Scaling

    spec = Path(__file__).resolve().parent.parent / "specs" / "powertrain_robust.toml"
    problem = pwactl.load_spec(spec)
    sc = Scaling.from_problem(problem)
    J_l, k = problem.parameters["J_l"], problem.parameters["k"]
    for ph in problem.phases:
        unc = ph.uncertainty
        assert set(unc.parameters) == {"invJ_l", "k"}
        lo, hi = unc.parameters["invJ_l"]
        assert np.isclose(1 / lo, 1.2 * J_l) and np.isclose(1 / hi, 0.8 * J_l)
        assert np.allclose(unc.parameters["k"], (0.95 * k, 1.05 * k))
        assert all(len(models) == 4 for models in unc.vertex_models)
        # vertex v sets parameter j high where bit j is set (invJ_l bit 0, k bit 1): vertices
        # 0 and 2 differ in k alone, which moves co+ but not the backlash mode
        names = [m.name for m in problem.modes]
        co_plus, bl = unc.vertex_models[names.index("co+")], unc.vertex_models[names.index("bl")]
        assert not np.allclose(co_plus[0][0], co_plus[2][0])
        assert np.allclose(bl[0][0], bl[2][0]) and not np.allclose(bl[0][0], bl[1][0])
        assert np.max(np.maximum(-unc.w_lo, unc.w_hi) / sc.sx) < 1e-5


def test_a_delay_beyond_the_bound_is_refused_before_any_matrix(tmp_path):
    """input_delay = 100000 once asked for a 75 GiB matrix."""
    from pwactl.spec.delay import MAX_INPUT_DELAY

    err, text = spec_error(delayed(tmp_path, 100000))
    assert err.key == "system.input_delay" and f"<= {MAX_INPUT_DELAY}" in text
