"""The scaled parameter vector Θ₂ and the regressor Y₂ (eq. 2 and eq. 5).

Y₂ Θ₂ = A⁻¹(M a + C v + D v + K q + G) is checked against the plain-autodiff matrices of
conftest._plain_autodiff, and the columns of Y₂ against the parameter derivatives ∂τ/∂φ of the
plain-autodiff inverse dynamics τ (linear in the physical parameters φ): row j of the scaled
dynamics is τ_j / a_{g(j)} = Σ_φ (∂τ_j/∂φ) φ / a_{g(j)}, so column (φ, g) of Y₂ is ∂τ/∂φ on the rows
of group g and zero elsewhere, and summing the columns of φ over its groups gives ∂τ/∂φ back.
"""

import numpy as np
from conftest import BUILTINS

import hyriso_jax as hj


def close(actual, desired, tol=1e-10):
    desired = np.asarray(desired)
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=tol * scale)


# ---------------------------------------------------------------------------------------------
# the paper's Θ₂ and Y₂
# ---------------------------------------------------------------------------------------------
def test_paper_theta_values_and_names(ref):
    robot = hj.paper_robot()
    assert tuple(hj.theta_names(robot)) == ref["theta_names"]
    np.testing.assert_allclose(np.asarray(hj.theta(robot)), ref["theta"], rtol=1e-15, atol=0)
    assert robot.structure.n_theta == 13


def test_paper_uncertainty_bound(ref):
    """‖0.05·1 − Θ₂‖ = 7.5753 (the paper's bound ‖Θ̃₀‖ ≤ 7.576)."""
    bound = float(np.linalg.norm(0.05 - np.asarray(hj.theta(hj.paper_robot()))))
    assert round(bound, 4) == ref["theta_bound"]
    assert bound <= 7.576


def test_paper_regressor_at_q0(ref, paper_lib):
    out = paper_lib["outputs"]["paper"]
    Y = out["Y2"][0]
    np.testing.assert_allclose(Y, ref["Y2"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(Y @ out["theta"][0], ref["Y2_theta"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(out["tau0"][0], ref["Y2_theta"], atol=1e-9, rtol=0)


def test_paper_regressor_times_theta_at_random_states(paper_lib):
    """Y₂Θ₂ = A⁻¹τ at every random state and for the three parameter sets (one of them with
    random lengths, masses, gains and gravity)."""
    for _label, out in paper_lib["outputs"].items():
        close(np.einsum("nij,nj->ni", out["Y2"], out["theta"]), out["tau0"])


# ---------------------------------------------------------------------------------------------
# every design (plain fixture: random states, gravity on)
# ---------------------------------------------------------------------------------------------
def _layout(robot):
    s = robot.structure
    return [(s.param_names[k], k, g) for k, g in s.theta_layout]


def test_theta_entries_are_parameter_over_gain(plain):
    """Each Θ₂ entry 'φ/g' equals parameters()[φ] / parameters()[g] (read from its name)."""
    robot = plain["robot"]
    params = {k: float(v) for k, v in robot.parameters().items()}
    names = hj.theta_names(robot)
    theta = plain["theta"][0]
    assert len(names) == len(theta) == robot.structure.n_theta == len(set(names))
    for name, value in zip(names, theta):
        phi, g = name.split("/")
        assert phi in robot.structure.param_names and g in robot.structure.group_names
        np.testing.assert_allclose(value, params[phi] / params[g], rtol=1e-15)


def test_regressor_times_theta_equals_scaled_inverse_dynamics(plain):
    lhs = np.einsum("nij,nj->ni", plain["Y2"], plain["theta"])
    rhs = plain["tau"] / np.diagonal(plain["A"], axis1=1, axis2=2)
    close(lhs, rhs)
    assert np.max(np.abs(rhs)) > 1.0


def test_regressor_columns_vanish_outside_their_group(plain):
    robot = plain["robot"]
    var_group = np.array(robot.structure.var_group)
    Y = plain["Y2"]
    for c, (name, _, g) in enumerate(_layout(robot)):
        outside = var_group != g
        assert np.all(Y[:, outside, c] == 0.0), name
        assert np.max(np.abs(Y[:, ~outside, c])) > 1e-6, f"column {name} is structurally zero"


def test_regressor_columns_are_parameter_derivatives(plain):
    """Σ_g Y₂[:, (φ, g)] = ∂τ/∂φ of the plain-autodiff inverse dynamics, for every φ."""
    robot = plain["robot"]
    Y, dtau = plain["Y2"], plain["dtau_dvalues"]
    layout = _layout(robot)
    for k, phi in enumerate(robot.structure.param_names):
        cols = [c for c, (_, kk, _) in enumerate(layout) if kk == k]
        assert cols, f"parameter {phi} has no Θ₂ entry"
        close(Y[:, :, cols].sum(axis=-1), dtau[:, :, k])


def test_rows_not_reached_are_zero_derivatives(plain):
    """A combination (φ, g) left out of Θ₂ really is structurally zero: ∂τ_j/∂φ = 0 on the rows j of g."""
    robot = plain["robot"]
    s = robot.structure
    present = set(s.theta_layout)
    var_group = np.array(s.var_group)
    dtau = plain["dtau_dvalues"]
    for k in range(len(s.param_names)):
        for g in range(s.n_groups):
            if (k, g) not in present:
                np.testing.assert_allclose(dtau[:, var_group == g, k], 0.0, atol=1e-12)


def test_regressor_does_not_depend_on_physical_values(plain):
    """Y₂(q, q̇, v, a) depends on the geometry (and gravity) only, not on masses, inertias, k, d, gains."""
    close(plain["Y2_unit"], np.broadcast_to(plain["Y2"], plain["Y2_unit"].shape), tol=1e-13)


def test_theta_of_a_batch():
    """theta() maps a stacked batch of robots to a batch of Θ₂ (leading axis)."""
    robot = hj.rsrrss_robot()
    robots = [robot.replace(**{robot.structure.param_names[0]: m}) for m in (0.2, 0.4)]
    batch = np.asarray(hj.theta(hj.stack_robots(robots)))
    assert batch.shape == (2, robot.structure.n_theta)
    for b, r in zip(batch, robots):
        np.testing.assert_allclose(b, np.asarray(hj.theta(r)), rtol=1e-15)
    assert batch[1, 0] == 2 * batch[0, 0]


def test_builtin_beta_consistent_with_structure():
    for make in BUILTINS.values():
        s = make().structure
        assert s.n_theta == len(s.theta_names) == len(s.theta_layout)
        # soft damping and stiffness reach only their bending rows
        groups = {s.var_group[v] for v in s.soft_vars}
        for name in s.theta_names:
            phi, g = name.split("/")
            if phi in ("d", "k"):
                assert s.group_names.index(g) in groups
