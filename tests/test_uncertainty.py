"""Uncertainty models (``hyriso_jax.uncertainty``) and their configs: sample i is a pure
function of (seed, i); every distribution has its documented support and location; only what is
configured is perturbed; malformed models are refused with an error naming the field.

Nothing here solves an ODE.  Sampling is vmapped over the indices inside ``eqx.filter_jit``;
a model's distribution kinds are static (its numbers are leaves), so the perturbation tests all
share the distribution kinds of FULL_PARAMS / FULL_DEFAULT and each compiled sampler is reused.
"""

import jax

jax.config.update("jax_enable_x64", True)

from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.config import ConfigError, load_run, load_sweep  # noqa: E402
from hyriso_jax.disturbances import StepForce  # noqa: E402
from hyriso_jax.robot import paper_robot  # noqa: E402
from hyriso_jax.subtasks import ObstacleAvoidance  # noqa: E402
from hyriso_jax.uncertainty import UncertaintyError, make_uncertainty, sample_key  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper"
N_STAT = 4000  # samples for the distribution checks
N_SC = 400  # sampled scenarios for the perturbation checks
FULL_PARAMS = {"m1": {"dist": "lognormal", "sigma": 0.3}, "a1": {"dist": "uniform", "low": 3.0, "high": 5.0},
               "L2": {"dist": "uniform_rel", "rel": 0.1}, "m2": {"dist": "fixed"}}
FULL_DEFAULT = {"dist": "uniform_rel", "rel": 0.2}


@pytest.fixture(scope="module")
def robot():
    return paper_robot()


@pytest.fixture(scope="module")
def names(robot):
    return robot.parameter_names()


@pytest.fixture(scope="module")
def disturbed():
    return load_run(PAPER / "circle_adaptive_disturbed.toml").scenario


def flat(robot):
    return jnp.concatenate([robot.lengths, robot.values, robot.gains])


@eqx.filter_jit
def _robot_batch(model, robot, seed, idx):
    return jax.vmap(lambda i: flat(model.sample_robot(sample_key(seed, i), robot)))(idx)


@eqx.filter_jit
def _scenario_batch(model, scenario, seed, idx):
    return jax.vmap(lambda i: model.sample_scenario(sample_key(seed, i), scenario))(idx)


def robot_samples(model, robot, n=N_STAT, seed=0):
    """(n, k) sampled parameter vectors of samples 0..n-1 (vmapped), and the nominal (k,)."""
    return np.asarray(_robot_batch(model, robot, jnp.uint32(seed), jnp.arange(n, dtype=jnp.int32))), np.asarray(flat(robot))


def scenario_samples(model, scenario, seed=0, idx=None):
    """Scenarios of samples 0..N_SC-1 (or of ``idx``), vmapped over the index."""
    idx = jnp.arange(N_SC, dtype=jnp.int32) if idx is None else jnp.asarray(idx, jnp.int32)
    return _scenario_batch(model, scenario, jnp.uint32(seed), idx)


def full(robot, **kw):
    """A model with the FULL_* distributions and the given perturbations (same static kinds)."""
    return make_uncertainty(robot, params=FULL_PARAMS, default=FULL_DEFAULT, **kw)


def assert_trees_equal(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def full_model(robot):
    """Every kind of distribution and every perturbation switched on."""
    return full(robot, q0_halfwidth=0.1, force_rel=0.2, force_angle=0.3, onset_halfwidth=1.0, obstacle_halfwidth=0.1)


# ---------------------------------------------------------------------------------------------
# sample i = f(seed, i)
# ---------------------------------------------------------------------------------------------
def test_sample_is_a_pure_function_of_seed_and_index(full_model, disturbed):
    # alone, eagerly, with Python ints (as ``hyriso run-sample`` samples it)
    alone = full_model.sample_scenario(sample_key(7, 5), disturbed)
    assert_trees_equal(full_model.sample_scenario(sample_key(7, 5), disturbed), alone)  # repeatable
    # inside vmapped batches (traced uint32 seed, int32 indices, as batch_metrics passes them)
    idx_a = np.arange(N_SC)
    idx_b = np.roll(np.arange(N_SC) + 3, 7)  # another batch: index 5 at another position
    batch = scenario_samples(full_model, disturbed, seed=7, idx=idx_a)
    other = scenario_samples(full_model, disturbed, seed=7, idx=idx_b)
    row_b = int(np.flatnonzero(idx_b == 5)[0])
    for b, row in ((batch, 5), (other, row_b)):
        got = jax.tree.map(lambda x: x[row], b)
        assert jax.tree.structure(got) == jax.tree.structure(alone)
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(alone)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-15, atol=0)
    assert_trees_equal(jax.tree.map(lambda x: x[5], batch), jax.tree.map(lambda x: x[row_b], other))
    # the sampled things really vary across the batch
    for leaf in (batch.plant.values[:, 0], batch.q0[:, 0], batch.disturbance.onset):
        assert np.unique(np.asarray(leaf)).size == N_SC


def test_different_seeds_and_indices_differ(full_model, robot, names):
    a, nom = robot_samples(full_model, robot, n=16, seed=0)
    b, _ = robot_samples(full_model, robot, n=16, seed=1)
    varied = [k for k, n in enumerate(names) if n not in ("L1", "L3", "L4", "m2")]
    assert np.all(a[:, varied] != b[:, varied])  # other seed, same index
    assert np.all(a[5, varied] != a[6, varied])  # same seed, other index
    fixed = [names.index(n) for n in ("L1", "L3", "L4", "m2")]
    np.testing.assert_array_equal(a[:, fixed], b[:, fixed])
    assert not np.array_equal(np.asarray(sample_key(0, 5)), np.asarray(sample_key(1, 5)))


# ---------------------------------------------------------------------------------------------
# distributions
# ---------------------------------------------------------------------------------------------
def test_uniform_rel_within_bounds_with_nominal_mean(robot):
    rel = 0.2
    model = make_uncertainty(robot, default={"dist": "uniform_rel", "rel": rel})
    x, nom = robot_samples(model, robot)
    n_len = robot.structure.n_links
    np.testing.assert_array_equal(x[:, :n_len], np.broadcast_to(nom[:n_len], x[:, :n_len].shape))  # lengths fixed
    ratio = x[:, n_len:] / nom[n_len:]
    assert np.all(ratio >= 1 - rel - 1e-12) and np.all(ratio <= 1 + rel + 1e-12)
    assert np.all(ratio.min(0) < 1 - 0.95 * rel) and np.all(ratio.max(0) > 1 + 0.95 * rel)  # fills the interval
    tol = 4 * rel / np.sqrt(3 * N_STAT)  # 4 standard errors of the mean
    np.testing.assert_allclose(ratio.mean(0), 1.0, atol=tol)
    np.testing.assert_allclose(ratio.std(0), rel / np.sqrt(3), rtol=0.05)
    corr = np.corrcoef(ratio.T)[np.triu_indices(ratio.shape[1], 1)]
    assert np.max(np.abs(corr)) < 0.1  # independent draws per parameter


@pytest.fixture(scope="module")
def mixed(robot):
    """lognormal and uniform parameters, no default: the rest must stay fixed."""
    logn = {"m1": 0.3, "a2": 0.1}
    unif = {"a1": (3.0, 5.0), "k": (0.0, 0.1), "L3": (0.8, 1.2)}
    params = {n: {"dist": "lognormal", "sigma": s} for n, s in logn.items()}
    params.update({n: {"dist": "uniform", "low": lo, "high": hi} for n, (lo, hi) in unif.items()})
    x, nom = robot_samples(make_uncertainty(robot, params=params), robot)
    return logn, unif, x, nom


def test_lognormal_median_is_nominal(mixed, names):
    logn, _, x, nom = mixed
    for name, sigma in logn.items():
        k = names.index(name)
        assert np.all(x[:, k] > 0)
        logr = np.log(x[:, k] / nom[k])
        assert abs(np.median(logr)) < 4 * 1.2533 * sigma / np.sqrt(N_STAT)  # median = nominal
        assert abs(np.mean(logr)) < 4 * sigma / np.sqrt(N_STAT)
        assert np.std(logr) == pytest.approx(sigma, rel=0.06)


def test_uniform_within_low_high(mixed, names):
    _, unif, x, nom = mixed
    for name, (lo, hi) in unif.items():
        v = x[:, names.index(name)]
        assert np.all(v >= lo) and np.all(v <= hi)
        w = hi - lo
        assert v.min() < lo + 0.01 * w and v.max() > hi - 0.01 * w
        assert abs(v.mean() - (lo + hi) / 2) < 4 * w / np.sqrt(12 * N_STAT)
    k = names.index("a1")
    assert not np.isclose(x[:, k].mean(), nom[k], rtol=0.1)  # U(low, high) ignores the nominal 2.0


def test_unnamed_parameters_without_default_stay_fixed(mixed, names):
    logn, unif, x, nom = mixed
    const = np.all(x == nom, axis=0)
    assert {n for n, c in zip(names, const) if not c} == set(logn) | set(unif)


def test_fixed_and_default_and_lengths(full_model, robot, names):
    x, nom = robot_samples(full_model, robot, n=500)
    const = np.all(x == nom, axis=0)
    # named "fixed" stays, lengths stay unless named (L2 is), everything else takes the default
    assert {n for n, c in zip(names, const) if c} == {"L1", "L3", "L4", "m2"}
    r2 = x[:, names.index("L2")] / nom[names.index("L2")]
    assert np.all(np.abs(r2 - 1) <= 0.1 + 1e-12) and np.ptp(r2) > 0.15
    k = names.index("I1")
    assert np.all(np.abs(x[:, k] / nom[k] - 1) <= 0.2 + 1e-12) and np.ptp(x[:, k] / nom[k]) > 0.3


# ---------------------------------------------------------------------------------------------
# state and environment perturbations
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("halfwidth", [0.1, [0.1, 0.0, 0.2, 0.05]], ids=["scalar", "per-variable"])
def test_q0_perturbation_within_halfwidth(robot, disturbed, halfwidth):
    batch = scenario_samples(full(robot, q0_halfwidth=halfwidth), disturbed)
    hw = np.broadcast_to(np.asarray(halfwidth, float), (robot.n_vars,))
    dq = np.asarray(batch.q0) - np.asarray(disturbed.q0)
    assert np.all(np.abs(dq) <= hw + 1e-15)
    np.testing.assert_array_equal(dq[:, hw == 0], 0.0)
    assert np.all(np.abs(dq[:, hw > 0]).max(0) > 0.9 * hw[hw > 0])
    assert np.all(np.abs(np.mean(dq[:, hw > 0] / hw[hw > 0], axis=0)) < 0.15)
    np.testing.assert_array_equal(np.asarray(batch.qd0), np.broadcast_to(np.asarray(disturbed.qd0), batch.qd0.shape))
    np.testing.assert_array_equal(np.asarray(batch.t1), float(disturbed.t1))


def _force_stats(batch, nominal):
    f = np.asarray(batch.disturbance.force)
    f0 = np.asarray(nominal.disturbance.force)
    mag = np.linalg.norm(f, axis=1) / np.linalg.norm(f0)
    ang = np.arctan2(f0[0] * f[:, 1] - f0[1] * f[:, 0], f @ f0)
    return mag, ang, np.asarray(batch.disturbance.onset) - np.asarray(nominal.disturbance.onset)


@pytest.mark.parametrize("kw", [{}, {"force_rel": 0.3}, {"force_angle": 0.4}, {"onset_halfwidth": 1.5},
                                {"force_rel": 0.3, "force_angle": 0.4, "onset_halfwidth": 1.5}],
                         ids=["none", "magnitude", "angle", "onset", "all"])
def test_disturbance_perturbed_only_when_configured(robot, disturbed, kw):
    assert isinstance(disturbed.disturbance, StepForce)
    batch = scenario_samples(full(robot, **kw), disturbed)
    mag, ang, donset = _force_stats(batch, disturbed)
    rel, width, hw = kw.get("force_rel", 0.0), kw.get("force_angle", 0.0), kw.get("onset_halfwidth", 0.0)
    for x, h in ((mag - 1, rel), (ang, width), (donset, hw)):
        if h == 0:
            np.testing.assert_allclose(x, 0.0, atol=1e-14)
        else:
            assert np.all(np.abs(x) <= h + 1e-12) and np.abs(x).max() > 0.9 * h
    if not kw:
        np.testing.assert_array_equal(np.asarray(batch.disturbance.force),
                                      np.broadcast_to(np.asarray(disturbed.disturbance.force), (N_SC, 2)))
        np.testing.assert_array_equal(np.asarray(batch.disturbance.onset), float(disturbed.disturbance.onset))
        np.testing.assert_array_equal(np.asarray(batch.q0), np.broadcast_to(np.asarray(disturbed.q0), batch.q0.shape))
    assert batch.disturbance.entry == disturbed.disturbance.entry


def test_obstacles_shifted_in_monitor_and_subtask_alike(robot):
    nominal = load_run(PAPER / "lines_adaptive_subtask.toml").scenario
    subs = [k for k, s in enumerate(nominal.subtasks) if isinstance(s, ObstacleAvoidance)]
    assert len(subs) == 1 and nominal.obstacles is not None
    hw = 0.1
    batch = scenario_samples(full(robot, obstacle_halfwidth=hw), nominal)
    c0 = np.asarray(nominal.obstacles.centers)
    shift = np.asarray(batch.obstacles.centers) - c0
    assert np.all(np.abs(shift) <= hw + 1e-15) and np.abs(shift).max() > 0.9 * hw
    assert np.unique(shift[0]).size == shift[0].size  # every coordinate shifted on its own
    assert np.unique(shift[:, 0, 0]).size == N_SC  # and differently per sample
    for field in ("r", "R", "sigmas"):
        np.testing.assert_array_equal(np.asarray(getattr(batch.obstacles, field))[0], np.asarray(getattr(nominal.obstacles, field)))
    sub = batch.subtasks[subs[0]]
    assert isinstance(sub, ObstacleAvoidance) and sub.links == nominal.obstacles.links
    np.testing.assert_array_equal(np.asarray(sub.centers), np.asarray(batch.obstacles.centers))  # identical shift
    # without obstacle perturbation, nothing moves
    same = scenario_samples(full(robot), nominal)
    np.testing.assert_array_equal(np.asarray(same.obstacles.centers), np.broadcast_to(c0, (N_SC,) + c0.shape))
    np.testing.assert_array_equal(np.asarray(same.subtasks[subs[0]].centers), np.broadcast_to(c0, (N_SC,) + c0.shape))


# ---------------------------------------------------------------------------------------------
# malformed models
# ---------------------------------------------------------------------------------------------
MALFORMED = [
    # id, make_uncertainty kwargs, TOML [uncertainty] body, words the message must contain
    ("negative-sigma", {"params": {"m1": {"dist": "lognormal", "sigma": -0.1}}},
     'params = { m1 = { dist = "lognormal", sigma = -0.1 } }', ("m1", "sigma", ">= 0")),
    ("unknown-parameter", {"params": {"m9": {"dist": "lognormal", "sigma": 0.1}}},
     'params = { m9 = { dist = "lognormal", sigma = 0.1 } }', ("m9", "unknown parameter")),
    ("bounds-reversed", {"params": {"a1": {"dist": "uniform", "low": 2.0, "high": 1.0}}},
     'params = { a1 = { dist = "uniform", low = 2.0, high = 1.0 } }', ("a1", "reversed")),
    ("unknown-distribution", {"params": {"a1": {"dist": "gauss", "sigma": 1.0}}},
     'params = { a1 = { dist = "gauss", sigma = 1.0 } }', ("a1.dist", "gauss")),
    ("missing-field", {"params": {"a1": {"dist": "uniform", "low": 1.0}}},
     'params = { a1 = { dist = "uniform", low = 1.0 } }', ("a1.high", "missing")),
    ("missing-dist", {"params": {"a1": {"rel": 0.1}}},
     'params = { a1 = { rel = 0.1 } }', ("a1", "dist")),
    ("rel-one", {"default": {"dist": "uniform_rel", "rel": 1.0}},
     'default = { dist = "uniform_rel", rel = 1.0 }', ("default.rel", "[0, 1)")),
    ("rel-above-one", {"params": {"k": {"dist": "uniform_rel", "rel": 1.5}}},
     'params = { k = { dist = "uniform_rel", rel = 1.5 } }', ("k.rel",)),
    ("negative-low", {"params": {"d": {"dist": "uniform", "low": -1.0, "high": 1.0}}},
     'params = { d = { dist = "uniform", low = -1.0, high = 1.0 } }', ("d.low",)),
    ("not-a-number", {"params": {"a1": {"dist": "uniform_rel", "rel": "0.1"}}},
     'params = { a1 = { dist = "uniform_rel", rel = "0.1" } }', ("a1.rel", "number")),
    ("extra-key", {"params": {"a1": {"dist": "uniform_rel", "rel": 0.1, "sigma": 0.2}}},
     'params = { a1 = { dist = "uniform_rel", rel = 0.1, sigma = 0.2 } }', ("a1", "sigma")),
    ("negative-q0", {"q0_halfwidth": -0.1}, "q0 = { halfwidth = -0.1 }", ("q0.halfwidth",)),
    ("negative-obstacles", {"obstacle_halfwidth": -0.1}, "obstacles = { halfwidth = -0.1 }", ("obstacles.halfwidth",)),
    ("negative-onset", {"onset_halfwidth": -1.0}, "disturbance = { onset = -1.0 }", ("disturbance.onset",)),
]


@pytest.mark.parametrize("case", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_make_uncertainty_refuses_malformed_model(robot, case):
    _, kw, _, words = case
    with pytest.raises(UncertaintyError) as exc:
        make_uncertainty(robot, **kw)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def _sweep_file(tmp_path, body):
    p = tmp_path / "bad_sweep.toml"
    p.write_text(f'name = "bad"\nrun = "{PAPER / "circle_adaptive.toml"}"\n\n'
                 f'[controllers.adaptive]\nkind = "adaptive"\ntheta0 = 0.05\n\n[uncertainty]\n{body}\n')
    return p


@pytest.mark.parametrize("case", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_load_sweep_refuses_malformed_uncertainty(tmp_path, case):
    _, _, body, words = case
    p = _sweep_file(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        load_sweep(p)
    msg = str(exc.value)
    assert str(p) in msg and "uncertainty" in msg
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize("body, words", [
    ("q0 = { halfwidth = [0.1, 0.1] }", ("q0.halfwidth",)),  # 2 numbers for 4 variables
    ("q0 = 0.1", ("q0",)),  # not a table
    ("params = 3", ("params",)),  # not a table
    ("params = { a1 = 0.2 }", ("a1",)),  # a number instead of a {dist = ...} table
], ids=["q0-length", "q0-not-a-table", "params-not-a-table", "param-not-a-table"])
def test_load_sweep_refuses_malformed_uncertainty_structure(tmp_path, body, words):
    """Every config error is a ConfigError naming the file and the field (config.py's
    contract; the CLI turns only ConfigError into exit code 2)."""
    p = _sweep_file(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        load_sweep(p)
    msg = str(exc.value)
    assert str(p) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_valid_uncertainty_table_builds_the_configured_model(tmp_path, robot, names):
    p = _sweep_file(tmp_path, 'default = { dist = "uniform_rel", rel = 0.2 }\n'
                              'params = { a1 = { dist = "uniform", low = 1.0, high = 3.0 }, L2 = { dist = "lognormal", sigma = 0.1 } }\n'
                              'q0 = { halfwidth = [0.1, 0.0, 0.2, 0.05] }\n'
                              'disturbance = { magnitude_rel = 0.2, angle = "pi/8", onset = 1.0 }\n'
                              'obstacles = { halfwidth = 0.05 }')
    model = load_sweep(p).model
    ref = make_uncertainty(robot, params={"a1": {"dist": "uniform", "low": 1.0, "high": 3.0},
                                          "L2": {"dist": "lognormal", "sigma": 0.1}},
                           default={"dist": "uniform_rel", "rel": 0.2}, q0_halfwidth=[0.1, 0.0, 0.2, 0.05],
                           force_rel=0.2, force_angle=np.pi / 8, onset_halfwidth=1.0, obstacle_halfwidth=0.05)
    assert model.names == names and model.codes == ref.codes
    for x, y in zip(jax.tree.leaves(model), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-15)
    assert eqx.tree_equal(model, ref) is not False
