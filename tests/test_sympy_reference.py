"""The library against the independent sympy derivation of the 2R2S robot (tests/sympy_reference.py).

61 states (the reference state and 60 random ones; 6 with θ3 = θ4 = 0 exactly, 4 with θ3 = 0,
4 with θ4 = 0), three parameter sets: the paper's, the paper's with a non-zero gravity vector, and
random lengths/masses/inertias/gains with gravity.  Library outputs come from one compiled,
vmapped call (conftest.paper_lib).
"""

import numpy as np
import pytest
import sympy_reference as sr  # noqa: E402  (an import error in the reference must fail, not skip)
from conftest import N_PAPER_RANDOM, RANDOM_PAPER_PARAMS

PARAM_SETS = {
    "paper": {},
    "gravity": dict(g=(0.3, -9.81)),
    "random": RANDOM_PAPER_PARAMS,
}
TOL = 1e-10


@pytest.fixture(scope="module")
def symbolic(paper_lib):
    """sympy_reference evaluated at every state for every parameter set."""
    q, qd, v, a = paper_lib["states"]
    out = {}
    for label, params in PARAM_SETS.items():
        rows = []
        for i in range(q.shape[0]):
            rows.append(dict(
                h=sr.tip(q[i], **params), J=sr.tip_jacobian(q[i], **params), M=sr.mass_matrix(q[i], **params),
                C=sr.coriolis(q[i], qd[i], **params), G=sr.gravity_vector(q[i], **params),
                T=sr.kinetic_energy(q[i], qd[i], **params), Ug=sr.potential_energy(q[i], **params),
                Y2=sr.regressor(q[i], qd[i], v[i], a[i], **params),
                tau0=sr.tau0(q[i], qd[i], v[i], a[i], **params),
            ))
        out[label] = {k: np.array([r[k] for r in rows]) for k in rows[0]}
        out[label]["theta"] = sr.theta2(**params)
    return out


def close(actual, desired, tol=TOL, what=""):
    desired = np.asarray(desired)
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=tol * scale, err_msg=what)


def test_states_cover_straight_soft_links(paper_lib):
    q = paper_lib["states"][0]
    assert q.shape[0] == N_PAPER_RANDOM + 1 >= 50
    both = np.all(q[:, 2:] == 0.0, axis=1)
    only3 = (q[:, 2] == 0.0) & (q[:, 3] != 0.0)
    only4 = (q[:, 3] == 0.0) & (q[:, 2] != 0.0)
    assert both.sum() >= 4 and only3.sum() >= 3 and only4.sum() >= 3
    assert np.all(np.abs(q[~(both | only3 | only4)][:, 2:]) > 0)


def test_reference_parameters_match(paper_lib):
    """The robots fed to the library carry exactly the parameter sets given to sympy."""
    for label, params in PARAM_SETS.items():
        np.testing.assert_allclose(paper_lib["outputs"][label]["theta"][0], sr.theta2(**params), rtol=1e-15, err_msg=label)
    g = np.asarray(paper_lib["robots"]["random"].gravity)
    np.testing.assert_array_equal(g, RANDOM_PAPER_PARAMS["g"])


@pytest.mark.parametrize("label", list(PARAM_SETS))
@pytest.mark.parametrize("key", ["h", "J", "M", "C", "G", "T", "Y2", "tau0"])
def test_library_matches_sympy(paper_lib, symbolic, label, key):
    lib = paper_lib["outputs"][label][key]
    ref = symbolic[label][key]
    assert lib.shape == ref.shape
    assert np.all(np.isfinite(lib))
    close(lib, ref, what=f"{label}: {key}")


@pytest.mark.parametrize("label", list(PARAM_SETS))
def test_energies_match_sympy(paper_lib, symbolic, label):
    """Gravity energy equals sympy's U; the library's U adds the elastic ½ k (θ3² + θ4²)."""
    out = paper_lib["outputs"][label]
    q = paper_lib["states"][0]
    close(out["Ug"], symbolic[label]["Ug"], what="U_g")
    k = {**sr.PAPER_PARAMS, **PARAM_SETS[label]}["k"]
    close(out["U"], symbolic[label]["Ug"] + 0.5 * k * (q[:, 2] ** 2 + q[:, 3] ** 2), what="U")


def test_gravity_is_really_on(symbolic):
    assert np.all(symbolic["paper"]["G"] == 0.0)
    assert np.min(np.abs(symbolic["gravity"]["G"]).max(axis=1)) > 0.1
    assert np.min(np.abs(symbolic["random"]["G"]).max(axis=1)) > 0.1


def test_theta_names_match_sympy_order(paper_lib):
    """Same Θ₂ order; the library spells the motor mass 'mm2' and the end effector 'm*'."""
    import hyriso_jax as hj

    lib = [n.replace("mm2", "mm").replace("m*", "mstar") for n in hj.theta_names(paper_lib["robots"]["paper"])]
    assert lib == list(sr.THETA2_NAMES)


def test_sympy_regressor_times_theta(symbolic):
    """Sanity of the reference itself: its Y₂Θ₂ equals its directly evaluated A⁻¹τ."""
    for label, out in symbolic.items():
        close(np.einsum("nij,j->ni", out["Y2"], out["theta"]), out["tau0"], what=label)
