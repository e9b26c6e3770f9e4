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
