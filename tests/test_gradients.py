"""Forward-mode and reverse-mode gradients of the tuning objective (hyriso_jax.objective) agree
with each other (1e-6 relative, the same solver) and with central differences (1e-4), for the
adaptive loop (with the obstacle subtask's weight among the gains) and for the robust loop (with
ρ and ε), float64, short horizons, tight tolerances; forward mode also through ESDIRK5, the
robust loop's own solver, which reverse mode does not use.  Also: what "auto" resolves to, the
config switch and its error, no retrace for new gain values.
"""

import jax

jax.config.update("jax_enable_x64", True)


import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gradient_cases import CASES, IDX, central, grad, problem  # noqa: E402

from hyriso_jax import objective as O  # noqa: E402
from hyriso_jax.config import ConfigError, load_tune, packaged_config  # noqa: E402
from hyriso_jax.gains import TuneError, initial_z  # noqa: E402


def check_forward_reverse_central(case):
    """Forward mode equals reverse mode (1e-6, the same solver) and central differences (1e-4)."""
    pf, z, loss_f, gf = grad(case, "forward")
    pr, _, loss_r, gr = grad(case, "reverse")
    assert pf.gradient == "forward" and pr.gradient == "reverse"
    assert loss_f == pytest.approx(loss_r, rel=1e-9)
    for name in gf:
        assert abs(float(gf[name])) > 1e-9, f"{name}: gradient too small to check"
        np.testing.assert_allclose(gf[name], gr[name], rtol=1e-6, err_msg=f"{case} {name}: forward vs reverse")
        fd = central(pf, z, name)
        assert float(gf[name]) == pytest.approx(fd, rel=1e-4), f"{case} {name}: forward {gf[name]} vs central {fd}"


def test_robust_forward_equals_reverse_equals_central_differences():
    """ρ and ε among the gains (the subtask weight: test_gradients_subtask.py, a file of its own
    so that the two reverse-mode compiles run on different test workers)."""
    check_forward_reverse_central("robust")


def test_forward_mode_through_esdirk5_matches_central_differences():
    """The robust loop on its own solver (ESDIRK5, whose Newton loop forward mode goes through)."""
    p, z, _, g = grad("robust", "forward", solver=None)
    assert "ESDIRK5" in type(O.resolve_solver(p.solver, p.nominal.controller, jnp.float64)).__name__
    for name in g:
        fd = central(p, z, name)
        assert abs(fd) > 1e-9
        assert float(g[name]) == pytest.approx(fd, rel=1e-4), f"{name}: forward {g[name]} vs central {fd}"


def test_boundary_term_is_rho_over_eps():
    c = CASES["robust"]
    p = problem(c["run_name"], 0.05, c["specs"], "forward", "tsit5", w_boundary=2.0)
    z = initial_z(p.specs, p.nominal)
    _, (mean, _) = O.batch_loss(z, p, IDX, n_devices=1)
    ctrl = p.nominal.controller
    assert float(mean["boundary"]) == pytest.approx(float(ctrl.rho) / float(ctrl.eps), rel=1e-12)


def test_auto_resolves_by_the_number_of_tuned_scalars():
    assert O.resolve_gradient("auto", O.FORWARD_MODE_MAX_SCALARS) == "forward"
    assert O.resolve_gradient("auto", O.FORWARD_MODE_MAX_SCALARS + 1) == "reverse"
    assert O.resolve_gradient("reverse", 1) == "reverse"
    with pytest.raises(TuneError, match=r"solver\.gradient: unknown 'fwd'; allowed: \['auto', 'forward', 'reverse'\]"):
        O.resolve_gradient("fwd", 3)
    # the shipped circle job tunes 6 scalars: forward mode
    assert load_tune("tuning/circle_adaptive").problem.gradient == "forward"


def test_config_switch_and_its_error(tmp_path):
    src = packaged_config("tuning/circle_adaptive").read_text()
    run = packaged_config("tuning/circle_adaptive").parent / "../paper/circle_adaptive.toml"
    src = src.replace('run = "../paper/circle_adaptive.toml"', f'run = "{run.resolve()}"')
    for mode in ("forward", "reverse"):
        (tmp_path / f"{mode}.toml").write_text(src.replace("[solver]\n", f'[solver]\ngradient = "{mode}"\n'))
        assert load_tune(tmp_path / f"{mode}.toml").problem.gradient == mode
    (tmp_path / "bad.toml").write_text(src.replace("[solver]\n", '[solver]\ngradient = "backward"\n'))
    with pytest.raises(ConfigError, match=r"bad\.toml: solver\.gradient: unknown 'backward'; allowed: \['auto', 'forward', 'reverse'\]"):
        load_tune(tmp_path / "bad.toml")


def test_forward_gradient_does_not_retrace_for_new_values():
    p, z, _, _ = grad("robust", "forward")
    traced = {"n": 0}
    orig = O._sample_terms_and_tangents

    def counting(index, ops):
        traced["n"] += 1
        return orig(index, ops)

    O._sample_terms_and_tangents = counting
    try:
        z2 = jax.tree.map(lambda v: v + 0.1, z)
        p2 = eqx.tree_at(lambda q: q.seed, p, jnp.asarray(11, jnp.uint32))
        jax.block_until_ready(O.loss_and_grad(z2, p2, np.array([4, 9]), n_devices=1))
    finally:
        O._sample_terms_and_tangents = orig
    assert traced["n"] == 0, "the forward-mode gradient retraced for new numeric values"
