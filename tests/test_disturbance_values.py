"""The sign and scale of a tip force in eq. (1): ``+ Jᵀ F`` (entry "physical") or ``+ A Jᵀ F``
(entry "scaled"), checked on the closed loop's q̈ at one state, independently of the disturbance
code: M(q) (q̈_F − q̈_0) must equal the generalised force, which is built here from
``tip_jacobian`` and ``actuator_gains`` (and J itself checked against finite differences of the
tip position).  Plus a power balance over a short run of the unactuated plant (p = 0): the
change of T + U equals the force's work ∫ (J q̇)·F dt minus the damping's dissipation.
"""

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.simulation import initial_state, loop_terms  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"
F = np.array([-2.0, 1.0])


@pytest.fixture(scope="module")
def scenario():
    return load_run(PAPER / "circle_adaptive.toml").scenario


def _with_disturbance(sc, dist):
    return eqx.tree_at(lambda s: s.disturbance, sc, dist, is_leaf=lambda x: x is None)


STATES = [
    (np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3]), np.zeros(4)),
    (np.array([0.3, -0.4, 0.7, -0.2]), np.array([0.5, -0.3, 0.8, 1.1])),
]


@pytest.mark.parametrize("entry", ["physical", "scaled"])
@pytest.mark.parametrize("k", range(len(STATES)))
def test_force_enters_eq1(scenario, entry, k):
    sc0 = scenario
    q, qd = (jnp.asarray(a) for a in STATES[k])
    t = jnp.asarray(1.3)
    plant = sc0.plant

    def qdd(sc):
        y = initial_state(sc)
        y = dict(y, q=q, qd=qd)
        return np.asarray(loop_terms(t, y, sc).qdd)

    base = qdd(sc0)
    with_f = qdd(_with_disturbance(sc0, hj.StepForce(F, onset=0.0, entry=entry)))
    M = np.asarray(hj.mass_matrix(plant, q))
    J = np.asarray(hj.tip_jacobian(plant, q))
    A = np.asarray(hj.actuator_gains(plant))
    # J is the Jacobian of the tip position (central differences)
    h = 1e-6
    Jfd = np.stack([(np.asarray(hj.tip_position(plant, q + h * ei)) - np.asarray(hj.tip_position(plant, q - h * ei))) / (2 * h)
                    for ei in np.eye(4)], axis=1)
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-7)
    tau = J.T @ F if entry == "physical" else A * (J.T @ F)
    np.testing.assert_allclose(M @ (with_f - base), tau, rtol=1e-9, atol=1e-10)
    # (and A is not the identity here, so "physical" and "scaled" really differ)
    assert np.max(np.abs(A - 1.0)) > 1e-3
    # before the onset the force is off
    late = qdd(_with_disturbance(sc0, hj.StepForce(F, onset=5.0, entry=entry)))
    np.testing.assert_array_equal(late, base)


def test_force_power_balance(scenario):
    """Plant alone, the controller switched off (p = 0 through Θ̂ = 0, K_s = 0, feedforward of a
    zero estimate): the change of the total energy T + U equals the force's work ∫ (J q̇)·F dt
    minus the damping's dissipation ∫ q̇ᵀ D q̇ dt, computed here from the saved states."""
    sc = scenario
    plant = sc.plant
    beta = np.asarray(sc.controller.theta0).shape
    ctrl = hj.NominalController(plant)  # (validated gains, then zeroed as leaves)
    ctrl = eqx.tree_at(lambda c: (c.ks, c.theta0), ctrl, (jnp.zeros(plant.n_vars), jnp.zeros(beta)))
    sc = eqx.tree_at(lambda s: s.controller, sc, ctrl)
    sc = eqx.tree_at(lambda s: s.t1, sc, jnp.asarray(1.0))
    sc = _with_disturbance(sc, hj.StepForce(F, onset=0.0, entry="physical"))
    cfg = hj.SolverConfig(rtol=1e-9, atol=1e-11, n_save=1001)
    tr = hj.simulate(sc, cfg)
    assert int(tr.status) == 0
    np.testing.assert_allclose(np.asarray(tr.p), 0.0, atol=1e-12)  # the plant really is unactuated
    t, q, qd = np.asarray(tr.t), np.asarray(tr.q), np.asarray(tr.qd)
    energy_fn = jax.jit(jax.vmap(lambda a, b: hj.kinetic_energy(plant, a, b) + hj.potential_energy(plant, a)))
    energy = np.asarray(energy_fn(jnp.asarray(q), jnp.asarray(qd)))
    D = np.asarray(hj.damping_matrix(plant))
    Js = np.asarray(jax.jit(jax.vmap(lambda a: hj.tip_jacobian(plant, a)))(jnp.asarray(q)))
    power_f = np.einsum("tij,tj,i->t", Js, qd, F)
    power_d = np.einsum("ti,ij,tj->t", qd, D, qd)
    dt = np.diff(t)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power_f[1:] + power_f[:-1]) * dt)])
    diss = np.concatenate([[0.0], np.cumsum(0.5 * (power_d[1:] + power_d[:-1]) * dt)])
    scale = np.max(np.abs(work)) + np.max(np.abs(diss))
    assert np.max(np.abs(work)) > 0.1  # the force does real work
    np.testing.assert_allclose(energy - energy[0], work - diss, rtol=0, atol=1e-4 * scale)
    # the opposite sign is far off: the check can tell +Jᵀ F from −Jᵀ F
    assert np.max(np.abs(energy - energy[0] - (-work - diss))) > 0.1 * scale
