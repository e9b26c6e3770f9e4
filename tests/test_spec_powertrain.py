"""The bundled powertrain spec against the paper's formulas, computed here independently."""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

import pwactl

SPECS = Path(__file__).resolve().parent.parent / "specs"

# Issue 2's numbers (Lagerberg R005/2007), typed in here, not read from the spec.
J_m, J_l, b_m, b_l, k, i, alpha, tau, T_l, Ts = 0.3, 140.0, 0.0, 5.6, 1e4, 12.0, 0.03, 0.1, 0.0, 0.01


def paper_model(mode):
    """Continuous (A, B, f) of eqs. (19)-(25)."""
    contact = np.array([[-b_m / J_m, 0, -k / (J_m * i), 1 / J_m],
                        [0, -b_l / J_l, k / J_l, 0],
                        [1 / i, -1, 0, 0],
                        [0, 0, 0, -1 / tau]])
    backlash = contact.copy()
    backlash[0, 2] = backlash[1, 2] = 0.0
    B = np.array([[0], [0], [0], [1 / tau]])
    f = {"co+": [k * alpha / (J_m * i), (-k * alpha - T_l) / J_l, 0, 0],
         "co-": [-k * alpha / (J_m * i), (k * alpha - T_l) / J_l, 0, 0],
         "bl": [0, -T_l / J_l, 0, 0]}[mode]
    return (backlash if mode == "bl" else contact), B, np.array(f, dtype=float)


def zoh_by_quadrature(A, B, f, T):
    """A_d = e^{AT}; B_d, f_d = (int_0^T e^{As} ds) B, f — by numerical quadrature."""
    Gamma, _ = quad_vec(lambda s: expm(A * s), 0.0, T, epsabs=1e-14, epsrel=1e-12)
    return expm(A * T), Gamma @ B, Gamma @ f


@pytest.fixture(scope="module")
def problem():
    return pwactl.load_spec(SPECS / "powertrain.toml")


def test_states_inputs_and_sample_time(problem):
    assert problem.states == ("omega_m", "omega_l", "theta_d", "T_m")
    assert problem.inputs == ("u",)
    assert problem.Ts == Ts and problem.discretization == "zoh"
    assert [m.name for m in problem.modes] == ["co-", "bl", "co+"]
    assert problem.units["theta_d"] == "rad" and problem.units["u"] == "Nm"
    raw = (SPECS / "powertrain.toml").read_bytes()
    import hashlib
    assert problem.spec_hash == hashlib.sha256(raw).hexdigest()
    assert problem.spec_text == raw.decode()


@pytest.mark.parametrize("mode", ["co-", "bl", "co+"])
def test_zoh_matches_independent_expm(problem, mode):
    Ac, Bc, fc = paper_model(mode)
    md = problem.mode(mode)
    assert np.allclose(md.Ac, Ac, rtol=0, atol=1e-12)
    assert np.allclose(md.Bc, Bc) and np.allclose(md.fc, fc)
    Ad, Bd, fd = zoh_by_quadrature(Ac, Bc, fc, Ts)
    assert np.allclose(md.A, Ad, rtol=1e-10, atol=1e-12)
    assert np.allclose(md.B, Bd, rtol=1e-8, atol=1e-14)
    assert np.allclose(md.f, fd, rtol=1e-8, atol=1e-14)


def test_zoh_reproduces_continuous_trajectory(problem):
    """One step of the discrete co- model equals integrating the ODE over Ts."""
    from scipy.integrate import solve_ivp
    Ac, Bc, fc = paper_model("co-")
    x0, u = np.array([300.0, 26.0, -0.05, 40.0]), np.array([80.0])
    sol = solve_ivp(lambda t, x: Ac @ x + Bc @ u + fc, (0, Ts), x0, rtol=1e-12, atol=1e-12,
                    method="DOP853")
    md = problem.mode("co-")
    assert np.allclose(md.A @ x0 + md.B @ u + md.f, sol.y[:, -1], rtol=1e-9, atol=1e-9)


def test_domains_partition_theta_d(problem):
    def mode_of(theta):
        x = np.array([100.0, 10.0, theta, 0.0])
        return [m.name for m in problem.modes if m.domain.contains_point(x, 0.0)]
    assert mode_of(-0.05) == ["co-"]
    assert mode_of(0.0) == ["bl"]
    assert mode_of(0.05) == ["co+"]
    assert mode_of(-alpha) == ["co-", "bl"]  # closed sets share the boundary
    assert mode_of(alpha) == ["bl", "co+"]


def test_initial_state_is_the_quasi_steady_condition(problem):
    sim = problem.simulation
    x0, u0 = sim.x0, sim.u0
    assert x0[3] == pytest.approx(-20.0) and u0[0] == pytest.approx(-20.0)
    assert x0[1] == pytest.approx(30.0)
    assert x0[0] == pytest.approx(i * 30.0)
    assert x0[2] <= -alpha  # in negative contact
    assert x0[2] == pytest.approx(-0.0444, abs=5e-4)
    Ac, Bc, fc = paper_model("co-")
    dx = Ac @ x0 + Bc @ u0 + fc
    assert dx[2] == pytest.approx(0.0, abs=1e-10)               # theta_d constant
    assert dx[0] / i - dx[1] == pytest.approx(0.0, abs=1e-10)   # d/dt(omega_m/i - omega_l) = 0
    assert dx[3] == pytest.approx(0.0, abs=1e-10)               # T_m steady
    assert dx[1] < 0 and dx[0] < 0                               # both sides decelerate
    assert sim.t_end == pytest.approx(0.6)
    assert sim.setpoints["a_request"] == pytest.approx(1.5)
    assert sim.initial_mode == "co-" and sim.lq_mode == "co+"
    assert sim.options["wheel_radius"] == pytest.approx(0.33)


def _sample(P, lo, hi, n, rng):
    pts = rng.uniform(lo, hi, size=(n, len(lo)))
    return pts[P.contains_points(pts, 0.0)]


def test_phase_sets_match_the_paper(problem):
    rng = np.random.default_rng(1)
    ap, co = problem.phase("approach"), problem.phase("contact")
    assert ap.modes == ("co-", "bl") and co.modes == ("bl", "co+")
    assert ap.hands_over_to == "contact" and co.hands_over_to is None
    assert ap.constraints.dim == 5 and ap.X.dim == 4 and ap.U.dim == 1
    lo = np.array([0, 0, -0.08, -20.0]); hi = np.array([720, 60, 0.14, 150.0])
    # random points: membership of X and target vs the paper's inequalities, written here
    pts = rng.uniform(lo - 1, hi + 1, size=(4000, 4))
    in_box = np.all((pts >= lo) & (pts <= hi), axis=1)
    band = (pts[:, 1] >= 10) & (pts[:, 1] <= 50)
    assert np.array_equal(ap.X.contains_points(pts, 0.0), in_box & band & (pts[:, 2] <= alpha))
    assert np.array_equal(co.X.contains_points(pts, 0.0), in_box & (pts[:, 2] >= alpha - 0.01))
    # approach target (26)-(28), sampled around it
    lo_t = np.array([0, 0, 0.02, -15.0]); hi_t = np.array([720, 60, 0.035, 15.0])
    pts = rng.uniform(lo_t, hi_t, size=(20000, 4))
    pts[:, 0] = i * pts[:, 1] + i * rng.uniform(-0.2, 0.7, size=len(pts))
    rel = pts[:, 0] / i - pts[:, 1]
    want = ((pts[:, 2] >= alpha - 0.005) & (pts[:, 2] <= alpha) & (rel >= 0) & (rel <= 0.5)
            & (np.abs(pts[:, 3]) <= 10) & np.all((pts >= lo) & (pts <= hi), axis=1)
            & (pts[:, 1] >= 10) & (pts[:, 1] <= 50))
    assert want.sum() > 100
    assert np.array_equal(ap.target.contains_points(pts, 0.0), want)
    # contact target (31), (27), (33)-(35), theta_d >= alpha
    lo_t = np.array([0, 0, 0.02, -20.0]); hi_t = np.array([720, 60, 0.14, 150.0])
    pts = rng.uniform(lo_t, hi_t, size=(40000, 4))
    pts[:, 0] = i * pts[:, 1] + i * rng.uniform(-0.15, 0.15, size=len(pts))
    pts[:, 3] = rng.uniform(-20, 150, size=len(pts))
    Ac, Bc, fc = paper_model("co+")
    dx = pts @ Ac.T + fc
    acc_l, rel_acc = dx[:, 1], dx[:, 0] / i - dx[:, 1]
    rel = pts[:, 0] / i - pts[:, 1]
    want = ((acc_l >= 1.2 / 0.33) & (np.abs(rel) <= 0.1) & (np.abs(rel_acc) <= 2)
            & (pts[:, 2] >= alpha) & np.all((pts >= lo) & (pts <= hi), axis=1))
    assert want.sum() > 50
    got = co.target.contains_points(pts, 0.0)
    # compare away from the boundary (the two computations round differently)
    margin = np.minimum.reduce([np.abs(acc_l - 1.2 / 0.33), np.abs(np.abs(rel) - 0.1),
                                np.abs(np.abs(rel_acc) - 2)])
    far = margin > 1e-9
    assert np.array_equal(got[far], want[far])


def test_input_bounds_and_stop_rules(problem):
    ap, co = problem.phase("approach"), problem.phase("contact")
    assert ap.U.contains_point([-200.0], 0) and ap.U.contains_point([150.0], 0)
    assert not ap.U.contains_point([-200.1], 0) and not ap.U.contains_point([150.1], 0)
    assert ap.stop.max_steps == 40 and co.stop.max_steps == 40
    cover = ap.stop.until_covers  # the tip-in envelope: a hull holding x0
    assert cover.hull_points is not None and cover.polytope.contains_point(problem.simulation.x0)
    assert co.stop.until_covers.phase == "approach"
    for ph in (ap, co):
        assert ph.target.contains_point(ph.cost.x_ref)
        assert np.all(np.linalg.eigvalsh(ph.cost.R) > 0)
        assert np.all(np.linalg.eigvalsh(ph.cost.P) >= -1e-9)
