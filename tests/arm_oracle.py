"""Independent NumPy implementation of the paper's plant, eqs. 3-7, for the tests.

Written from the paper (with the glitch corrections of docs/paper-notes.md), not from the Modelica
source or pycontrol: servo loops tau = sat(Kt Kv (Kp (u - q) - qd)), friction
D qd + (mu + mu_s exp(-(qd/v_st)^2)) tanh(qd/v_fric), mechanics
M(q) qdd + c(q, qd) + friction = tau.
"""

import numpy as np
from scipy.integrate import solve_ivp

PAPER = dict(Kp1=25.0, Kp2=25.0, Kv1=150.0, Kv2=150.0, Kt1=0.104, Kt2=0.061,
             tau_max1=2.0, tau_max2=1.0, k1=160.0, k2=161.0, JM1=4.0e-7, JM2=2.7e-7,
             m1=2.86, m2=2.19, l1=0.25, l2=0.215, lg1=0.11, lg2=0.105,
             D1=0.008, D2=0.008, mu1=0.0008, mu2=0.0008, mu_s1=0.0, mu_s2=0.0,
             v_st=0.01, v_fric=1e-3)


def params(**overrides):
    p = dict(PAPER)
    p.update(overrides)
    return p


def torque(p, q, qd, u):
    """Saturated motor torques (2,) [N.m]."""
    out = []
    for j in (1, 2):
        demand = p[f"Kt{j}"] * p[f"Kv{j}"] * (p[f"Kp{j}"] * (u[j - 1] - q[j - 1]) - qd[j - 1])
        out.append(np.clip(demand, -p[f"tau_max{j}"], p[f"tau_max{j}"]))
    return np.array(out)


def friction(p, qd):
    return np.array([
        p[f"D{j}"] * qd[j - 1]
        + (p[f"mu{j}"] + p[f"mu_s{j}"] * np.exp(-(qd[j - 1] / p["v_st"]) ** 2))
        * np.tanh(qd[j - 1] / p["v_fric"])
        for j in (1, 2)])


def mass_matrix(p, q):
    """M(q) (2, 2) [kg.m2] of eqs. 3, 5, 6: own inertias on the diagonal plus the
    acceleration-coupling interference terms."""
    m1, m2, l1, l2, lg1, lg2 = (p[k] for k in ("m1", "m2", "l1", "l2", "lg1", "lg2"))
    M1 = (p["k1"] ** 2 * p["JM1"] + m1 * lg1 ** 2 + m2 * (l1 ** 2 + lg2 ** 2)
          + m1 * l1 ** 2 / 3 + m2 * l2 ** 2 / 3)
    M2 = p["k2"] ** 2 * p["JM2"] + m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    a = m2 * l1 * lg2
    b = m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    c2 = np.cos(q[1])
    return np.array([[M1 + 2 * a * c2, b + a * c2], [b + a * c2, M2]])


def accelerations(p, q, qd, u):
    """qdd (2,) from eqs. 3, 5, 6 solved for the accelerations."""
    a = p["m2"] * p["l1"] * p["lg2"]
    s2 = np.sin(q[1])
    velocity_terms = np.array([-2 * a * qd[0] * qd[1] * s2 - a * qd[1] ** 2 * s2, a * qd[0] ** 2 * s2])
    return np.linalg.solve(mass_matrix(p, q), torque(p, q, qd, u) - velocity_terms - friction(p, qd))


def tool_point(p, q):
    """(x, y) [m], eq. 7."""
    return (p["l1"] * np.sin(q[0]) + p["l2"] * np.sin(q[0] + q[1]),
            p["l1"] * np.cos(q[0]) + p["l2"] * np.cos(q[0] + q[1]))


def simulate(p, t, u, x0=(0.0, 0.0, 0.0, 0.0), rtol=1e-12, atol=1e-14):
    """q (N, 2) under u[k] held over [t[k], t[k+1]), DOP853 restarted at every hold."""
    x = np.array(x0, dtype=float)
    q = np.empty((len(t), 2))
    q[0] = x[:2]
    for k in range(len(t) - 1):
        uk = u[k]
        sol = solve_ivp(lambda _t, s: np.concatenate([s[2:], accelerations(p, s[:2], s[2:], uk)]),
                        (t[k], t[k + 1]), x, method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        q[k + 1] = x[:2]
    return q


def inverse(p, q, qd, qdd, *, exact_sign=False):
    """Eq. 12 by hand, one state (2,) each: the command u, the motor torque, the
    interference torque i (eqs. 5-6) and the friction f that move the arm with (q, qd, qdd)
    below saturation. ``exact_sign``: sgn(qd) in place of tanh(qd / v_fric)."""
    a = p["m2"] * p["l1"] * p["lg2"]
    b = p["m2"] * p["lg2"] ** 2 + p["m2"] * p["l2"] ** 2 / 3
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    interference = np.array([
        2 * a * c2 * qdd[0] + (b + a * c2) * qdd[1] - 2 * a * qd[0] * qd[1] * s2 - a * qd[1] ** 2 * s2,
        (b + a * c2) * qdd[0] + a * qd[0] ** 2 * s2])
    sign = np.sign(qd) if exact_sign else np.tanh(np.asarray(qd) / p["v_fric"])
    f = np.array([p[f"D{j}"] * qd[j - 1] + (p[f"mu{j}"] + p[f"mu_s{j}"] * np.exp(-(qd[j - 1] / p["v_st"]) ** 2))
                  * sign[j - 1] for j in (1, 2)])
    own = np.diag(mass_matrix(p, np.array([q[0], np.pi / 2])))  # cos q2 = 0: the own inertias
    tau = own * qdd + interference + f
    kp = np.array([p["Kp1"], p["Kp2"]])
    kvkt = np.array([p["Kv1"] * p["Kt1"], p["Kv2"] * p["Kt2"]])
    return {"u": q + (kvkt * qd + tau) / (kp * kvkt), "torque": tau, "interference": interference, "friction": f}
