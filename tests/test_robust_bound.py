"""Theorem 2 (the robust law's uniform ultimate bound) on the paper's circle run.

The proof shows V̇ = −sᵀQs + sᵀY₂(Θ̃₀ + u) ≤ −λ_min(Q)‖s‖² + ερ/4 with Q = D₀ + K_s, so V̇ < 0
whenever ‖s‖ > δ = sqrt(ερ / (4 λ_min(Q))).  (The paper prints δ without the square root, which
is not dimensionally consistent with λ_min(Q)‖s‖² > ερ/4; the square root is used here.)
Checked: the bound (11) the theorem assumes holds for the paper's plant (‖Θ₀ − Θ₂‖ ≈ 7.576 ≤ ρ = 8,
the paper's own number); the saved s equals q̇ − J⁺(Ẋ_d − Λe) recomputed in NumPy; ‖s‖ enters
the ball of radius δ(ε) and stays in it; and the late ‖s‖ shrinks with ε.
"""

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"
HORIZON, N_SAVE, LATE = 5.0, 501, 3.0
EPS = (0.1, 0.02)


@pytest.fixture(scope="module")
def runs():
    rc = with_horizon(load_run(PAPER / "circle_robust.toml"), HORIZON, N_SAVE)
    sc = rc.scenario
    out = {}
    for eps in EPS:
        ctrl = hj.RobustController(sc.plant, eps=eps)  # the paper's Λ = 12 I, K_s = I, ρ = 8, Θ₀ = 0.05·1
        s2 = eqx.tree_at(lambda s: s.controller, sc, ctrl)
        out[eps] = (s2, hj.simulate(s2, rc.solver))
    return out


def delta(sc, eps):
    plant = sc.plant
    A = np.asarray(hj.actuator_gains(plant))
    D0 = np.asarray(hj.damping_matrix(plant)) / A[:, None]  # eq. (2): D₀ = A⁻¹ D
    Q = 0.5 * (D0 + D0.T) + np.diag(np.asarray(sc.controller.ks))
    rho = float(sc.controller.rho)
    return np.sqrt(eps * rho / (4.0 * np.linalg.eigvalsh(Q).min()))


def test_uncertainty_bound_11_holds():
    sc = load_run(PAPER / "circle_robust.toml").scenario
    err = np.linalg.norm(np.asarray(sc.controller.theta0) - np.asarray(hj.theta(sc.plant)))
    assert err == pytest.approx(7.576, abs=1e-3)  # the paper, Sec. V-A
    assert err <= float(sc.controller.rho) == 8.0


def test_saved_s_is_qdot_minus_v(runs):
    sc, tr = runs[EPS[0]]
    t, q, qd, x, s = (np.asarray(a) for a in (tr.t, tr.q, tr.qd, tr.x, tr.s))
    lam = np.asarray(sc.controller.lam)
    xd = np.stack([-0.75 + 1.75 * np.sin(np.pi * t / 4), 2.5 + np.cos(np.pi * t / 4)], -1)
    xd_dot = np.stack([1.75 * np.pi / 4 * np.cos(np.pi * t / 4), -np.pi / 4 * np.sin(np.pi * t / 4)], -1)
    for i in range(0, len(t), 50):
        J = np.asarray(hj.tip_jacobian(sc.plant, q[i]))
        v = np.linalg.pinv(J) @ (xd_dot[i] - lam @ (x[i] - xd[i]))  # eq. (3), no subtask (ψ = 0)
        np.testing.assert_allclose(s[i], qd[i] - v, rtol=0, atol=1e-9)


@pytest.mark.parametrize("eps", EPS)
def test_s_enters_and_stays_in_ultimate_ball(runs, eps):
    sc, tr = runs[eps]
    assert int(tr.status) == 0 and np.asarray(tr.valid).all()
    t = np.asarray(tr.t)
    sn = np.linalg.norm(np.asarray(tr.s), axis=1)
    d = delta(sc, eps)
    assert sn[0] > d  # it starts outside (otherwise "enters" says nothing)
    inside = sn <= d
    first = int(np.argmax(inside))
    assert inside[first] and t[first] < LATE
    assert inside[first:].all(), f"‖s‖ left the ball δ = {d:.4g} after t = {t[first]:.3g} s (max {sn[first:].max():.4g})"


def test_late_s_shrinks_with_eps(runs):
    t = np.asarray(runs[EPS[0]][1].t)
    late = t >= LATE
    big, small = (float(np.linalg.norm(np.asarray(runs[e][1].s), axis=1)[late].max()) for e in EPS)
    assert small < big
    # the bound scales at least like sqrt(ε) (ratio sqrt(5) ≈ 2.24 for ε 0.1 → 0.02); the loop does
    # better, about linearly (the boundary layer's gain ρ/ε)
    assert big / small > np.sqrt(EPS[0] / EPS[1])
