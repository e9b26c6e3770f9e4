"""Hand-built problems for the simulation tests (no tests here).

The powertrain of the paper (eqs. 13-39) with the numbers of issue 2, built
directly from the model dataclasses so the simulation tests do not depend on
the spec compiler.
"""

import numpy as np

from pwactl.geometry.polytope import Polytope
from pwactl.model import Cost, Mode, Phase, Problem, Simulation, StopRules, zoh_discretize

P = dict(J_m=0.3, J_l=140.0, b_m=0.0, b_l=5.6, k=1e4, i=12.0, alpha=0.03, tau_eng=0.1, r=0.33,
         T_l=0.0, T_m_min=-20.0, T_m_max=150.0, u_min=-200.0, u_max=150.0)
STATES = ("omega_m", "omega_l", "theta_d", "T_m")


def powertrain_matrices(p=P):
    """Continuous (Ac, Bc, fc) of co-, bl, co+ (paper eqs. 19-25)."""
    J_m, J_l, b_m, b_l, k, i, a, tau = (p[s] for s in ("J_m", "J_l", "b_m", "b_l", "k", "i", "alpha",
                                                        "tau_eng"))
    A_co = np.array([[-b_m / J_m, 0, -k / (J_m * i), 1 / J_m],
                     [0, -b_l / J_l, k / J_l, 0],
                     [1 / i, -1, 0, 0],
                     [0, 0, 0, -1 / tau]])
    A_bl = A_co.copy()
    A_bl[0, 2] = 0.0
    A_bl[1, 2] = 0.0
    B = np.array([[0.0], [0.0], [0.0], [1 / tau]])
    f_cop = np.array([k * a / (J_m * i), (-k * a - p["T_l"]) / J_l, 0, 0])
    f_com = np.array([-k * a / (J_m * i), (k * a - p["T_l"]) / J_l, 0, 0])
    f_bl = np.array([0, -p["T_l"] / J_l, 0, 0])
    return {"co-": (A_co, B, f_com), "bl": (A_bl, B, f_bl), "co+": (A_co, B, f_cop)}


def quasi_steady_x0(p=P, omega_l=30.0, T_m=-20.0):
    """Negative contact, both sides decelerating together (issue 2's scenario)."""
    s = (T_m / (p["J_m"] * p["i"]) + p["b_l"] * omega_l / p["J_l"]) / (
        p["k"] / p["J_l"] + p["k"] / (p["J_m"] * p["i"] ** 2))
    return np.array([p["i"] * omega_l, omega_l, s - p["alpha"], T_m])


def tip_in_options(p=P):
    """``[simulation.options]`` of the powertrain: the Fig. 3 layout and tip-in metrics."""
    return {"wheel_radius": p["r"], "figure": "tip_in", "metrics": "tip_in",
            "tip_in": {"motor_speed": "omega_m", "load_speed": "omega_l",
                       "displacement": "theta_d", "engine_torque": "T_m", "gap": p["alpha"],
                       "gear_ratio": p["i"], "contact_mode": "co+", "load_inertia": p["J_l"],
                       "load_damping": p["b_l"], "load_torque": p["T_l"]}}


def _row(**coef):
    return np.array([coef.get(s, 0.0) for s in STATES])


def powertrain_problem(p=P, Ts=0.01, lq_Q=None, lq_R=None, lq_Qi=None, options=None):
    a, i, k, J_l, J_m, b_l, b_m, r = (p[s] for s in ("alpha", "i", "k", "J_l", "J_m", "b_l", "b_m", "r"))
    mats = powertrain_matrices(p)
    e3 = _row(theta_d=1.0)
    domains = {"co-": Polytope([e3], [-a]), "bl": Polytope([-e3, e3], [a, a]),
               "co+": Polytope([-e3], [-a])}
    modes = []
    for name in ("co-", "bl", "co+"):
        Ac, Bc, fc = mats[name]
        A, B, f = zoh_discretize(Ac, Bc, fc, Ts)
        modes.append(Mode(name, A, B, f, domains[name], Ac, Bc, fc))
    lo = np.array([0.0, 0.0, -0.08, p["T_m_min"], p["u_min"]])
    hi = np.array([720.0, 60.0, 0.14, p["T_m_max"], p["u_max"]])
    box = Polytope.from_box(lo, hi)
    U = Polytope.from_box([p["u_min"]], [p["u_max"]])
    rel = _row(omega_m=1 / i, omega_l=-1.0)
    acc = _row(omega_l=-b_l / J_l, theta_d=k / J_l)        # omega_l' in co+ (plus -k alpha/J_l)
    H_C = _row(omega_m=-b_m / (J_m * i), omega_l=b_l / J_l, theta_d=-k / (J_m * i * i) - k / J_l,
               T_m=1 / (J_m * i))
    K_C = (k / (J_m * i * i) + k / J_l) * a
    t_app = Polytope([e3, -e3, rel, -rel, _row(T_m=1.0), _row(T_m=-1.0)],
                     [a, -(a - 0.005), 0.5, 0.0, 10.0, 10.0])
    t_con = Polytope([-acc, rel, -rel, H_C, -H_C, -e3],
                     [-1.2 / r - k * a / J_l, 0.1, 0.1, 2.0 - K_C, 2.0 + K_C, -a])
    cost = Cost(np.eye(4), np.eye(1) * 1e-4, np.eye(4), np.zeros(4), np.zeros(1))
    phases = []
    for name, extra_A, extra_b, pm, tgt, nxt in (
            ("approach", e3, a, ("co-", "bl"), t_app, "contact"),
            ("contact", -e3, -(a - 0.005), ("bl", "co+"), t_con, None)):
        C = Polytope(np.vstack([box.A, np.append(extra_A, 0.0)]), np.append(box.b, extra_b))
        X = Polytope(np.vstack([Polytope.from_box(lo[:4], hi[:4]).A, extra_A]),
                     np.append(Polytope.from_box(lo[:4], hi[:4]).b, extra_b))
        phases.append(Phase(name, pm, C, X, U, tgt, cost, StopRules(max_steps=30), nxt))
    c_rel = rel.reshape(-1, 1)
    sim = Simulation(
        x0=quasi_steady_x0(p), t_end=0.6, setpoints={"a_l": 1.5},
        lq_Q=(c_rel @ c_rel.T) * 10.0 if lq_Q is None else lq_Q,
        lq_R=np.eye(1) * 1e-5 if lq_R is None else lq_R,
        lq_Qi=1e2 if lq_Qi is None else lq_Qi,
        options=tip_in_options(p) if options is None else options)
    return Problem("powertrain-test", STATES, ("u",), {}, Ts, tuple(modes), tuple(phases), dict(p), sim,
                   "", "", "<test>")
