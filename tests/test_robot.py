"""Robot descriptions: the built-in designs, the TOML loader and its validation, the parameter view."""

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BUILTINS

import hyriso_jax as hj
from hyriso_jax.config import ConfigError, load_robot

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "robots"
PAPER_TOML = CONFIGS / "paper_2R2S.toml"


# ---------------------------------------------------------------------------------------------
# Built-in designs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, alpha", [("paper_2R2S", 4), ("RSRRSS", 9), ("RRRRSS", 6)])
def test_builtin_alpha(name, alpha):
    robot = BUILTINS[name]()
    assert robot.n_vars == alpha
    assert robot.structure.n_vars == alpha
    # α = (number of revolute joints) + (number of soft links)
    s = robot.structure
    assert s.joints.count("revolute") + s.kinds.count("soft") == alpha


def test_builtin_structure_matches_figures():
    assert hj.paper_robot().structure.kinds == ("rigid", "rigid", "soft", "soft")
    assert hj.paper_robot().structure.joints == ("revolute", "revolute", "fixed", "fixed")
    assert hj.rsrrss_robot().structure.kinds == ("rigid", "soft", "rigid", "rigid", "soft", "soft")
    assert set(hj.rsrrss_robot().structure.joints) == {"revolute"}
    assert hj.rrrrss_robot().structure.kinds == ("rigid",) * 4 + ("soft",) * 2
    assert hj.rrrrss_robot().structure.joints == ("revolute",) * 4 + ("fixed",) * 2


def test_q_ordering_joint_before_bending():
    """Within a soft link with a revolute joint the joint angle comes before θ."""
    s = hj.rsrrss_robot().structure
    assert s.joint_var == (0, 1, 3, 4, 5, 7)
    assert s.bend_var == (-1, 2, -1, -1, 6, 8)
    assert s.soft_vars == (2, 6, 8)
    s = hj.paper_robot().structure
    assert s.joint_var == (0, 1, -1, -1) and s.bend_var == (-1, -1, 2, 3)


def test_paper_robot_values():
    """The paper's parameters (Sec. V-A) as named parameters."""
    p = {k: float(v) for k, v in hj.paper_robot().parameters().items()}
    expected = dict(L1=1.0, L2=1.0, L3=1.0, L4=1.0, m1=0.3, I1=0.025, mm2=0.1, m2=0.3, I2=0.025,
                    m3=0.51, m4=0.51, d=0.05, k=0.03, a1=2.0, a2=0.1)
    expected["m*"] = 0.25
    assert p == expected
    assert np.all(np.asarray(hj.paper_robot().gravity) == 0.0)


def test_builtin_robot_by_name():
    for name, make in BUILTINS.items():
        assert hj.builtin_robot(name).structure == make().structure
    with pytest.raises(hj.RobotError, match="allowed") as exc:
        hj.builtin_robot("RRR")
    for name in BUILTINS:
        assert name in str(exc.value)


def test_describe_mentions_alpha_and_beta():
    text = hj.describe(hj.paper_robot())
    assert "α = 4" in text and "β = 13" in text
    assert "k/a2=0.3" in text


# ---------------------------------------------------------------------------------------------
# The parameter view
# ---------------------------------------------------------------------------------------------
def _leaves_equal(r1, r2):
    l1, l2 = jax.tree.leaves(r1), jax.tree.leaves(r2)
    return len(l1) == len(l2) and all(
        a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(l1, l2)
    )


@pytest.mark.parametrize("name", list(BUILTINS))
def test_parameter_view_round_trips(name):
    robot = BUILTINS[name]()
    params = robot.parameters()
    assert tuple(params) == robot.parameter_names()
    assert len(params) == robot.structure.n_links + len(robot.structure.param_names) + robot.structure.n_groups
    # replacing every parameter by its own value gives the same robot
    same = robot.replace(**params)
    assert same.structure == robot.structure and _leaves_equal(same, robot)
    # each parameter set individually reads back, and nothing else changes
    rng = np.random.default_rng(0)
    for pname in robot.parameter_names():
        val = float(rng.uniform(0.1, 2.0))
        new = robot.replace(**{pname: val}).parameters()
        assert float(new[pname]) == val
        for other, old in params.items():
            if other != pname:
                assert float(new[other]) == float(old), (pname, other)


def test_replace_unknown_name_lists_allowed():
    robot = hj.paper_robot()
    with pytest.raises(hj.RobotError) as exc:
        robot.replace(m7=1.0)
    msg = str(exc.value)
    assert "'m7'" in msg and "allowed" in msg
    for name in robot.parameter_names():
        assert name in msg
    with pytest.raises(hj.RobotError, match="L5"):
        robot.replace(L5=1.0)  # only 4 links


def test_replace_shared_parameter_moves_every_user():
    """Replacing the shared stiffness k changes K on both soft variables."""
    robot = hj.paper_robot().replace(k=0.7, d=0.2)
    np.testing.assert_array_equal(np.diag(np.asarray(hj.stiffness_matrix(robot))), [0, 0, 0.7, 0.7])
    np.testing.assert_array_equal(np.diag(np.asarray(hj.damping_matrix(robot))), [0, 0, 0.2, 0.2])


def test_astype_casts_every_leaf():
    r32 = hj.rsrrss_robot().astype(jnp.float32)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(r32))
    assert r32.structure == hj.rsrrss_robot().structure


def test_stack_robots_batches_leaves_and_rejects_other_structures():
    robots = [hj.paper_robot().replace(m1=m) for m in (0.2, 0.3, 0.4)]
    batch = hj.stack_robots(robots)
    assert batch.values.shape == (3, len(robots[0].structure.param_names))
    np.testing.assert_array_equal(np.asarray(batch.parameters()["m1"]), [0.2, 0.3, 0.4])
    with pytest.raises(hj.RobotError, match=r"robots\[1\]"):
        hj.stack_robots([hj.paper_robot(), hj.rrrrss_robot()])


def test_gravity_is_a_leaf():
    robot = eqx.tree_at(lambda r: r.gravity, hj.paper_robot(), jnp.array([0.3, -9.81]))
    np.testing.assert_array_equal(np.asarray(robot.gravity), [0.3, -9.81])
    assert robot.structure == hj.paper_robot().structure


# ---------------------------------------------------------------------------------------------
# TOML configs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(BUILTINS))
def test_builtin_is_the_packaged_toml(name):
    """One definition: the built-in robot is the packaged robot TOML, read by the validating
    loader (hyriso_jax.config.load_robot) to the last bit; the checkout's configs/robots is that
    same file (a link into the package)."""
    from hyriso_jax.builtin_robots import configs_dir

    packaged = configs_dir() / "robots" / f"{name}.toml"
    assert packaged.is_file() and Path(hj.__file__).parent in packaged.resolve().parents
    assert (CONFIGS / f"{name}.toml").resolve() == packaged.resolve()
    loaded = load_robot(packaged)
    builtin = BUILTINS[name]()
    assert hj.builtin_robot(name).structure == builtin.structure
    assert loaded.structure == builtin.structure
    for field in ("lengths", "values", "gains", "gravity"):
        a, b = np.asarray(getattr(loaded, field)), np.asarray(getattr(builtin, field))
        assert a.shape == b.shape and a.dtype == b.dtype == np.float64
        np.testing.assert_array_equal(a, b, err_msg=field)


def test_paper_robot_theta_and_values_from_the_conventions():
    """The paper robot's numbers (Sec. V-A) and its Θ₂, exactly: a changed packaged TOML fails here."""
    robot = hj.paper_robot()
    np.testing.assert_array_equal(np.asarray(robot.values), [0.3, 0.025, 0.1, 0.3, 0.025, 0.51, 0.51, 0.25, 0.05, 0.03])
    np.testing.assert_array_equal(np.asarray(robot.lengths), [1.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(robot.gains), [2.0, 0.1])
    np.testing.assert_allclose(np.asarray(hj.theta(robot)),
                               [0.15, 0.0125, 0.05, 0.15, 0.0125, 0.255, 5.1, 0.255, 5.1, 0.125, 2.5, 0.5, 0.3],
                               rtol=1e-15, atol=0)


def test_rsrrss_inertia_is_the_files_number():
    """RSRRSS's rigid inertia is the TOML's 0.016 (it used to be m L²/12 = 0.016000000000000004 in a
    second, Python definition)."""
    s = hj.rsrrss_robot().structure
    values = dict(zip(s.param_names, np.asarray(hj.rsrrss_robot().values).tolist()))
    inertias = [v for k, v in values.items() if k.startswith("I")]
    assert inertias and all(v == 0.016 for v in inertias), values


def test_load_robot_builtin_name():
    assert load_robot("RSRRSS").structure == hj.rsrrss_robot().structure


def _write_variant(tmp_path, old, new, count=1, source=PAPER_TOML):
    text = source.read_text()
    assert old in text, f"test bug: {old!r} not in {source.name}"
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, count))
    return path


MALFORMED = [
    # (id, old text, new text, words the message must contain)
    ("missing-mass", "length = 1.0\nmass = 0.3\n", "length = 1.0\n", ["links[0]", "mass", "missing"]),
    ("rigid-without-inertia", "inertia = 0.025\n", "", ["links[0].inertia", "missing"]),
    ("zero-length", "length = 1.0", "length = 0.0", ["links[0].length", "> 0"]),
    ("negative-length", "length = 1.0", "length = -1.0", ["links[0].length", "> 0"]),
    ("zero-mass", "mass = 0.51", "mass = 0.0", ["links[2].mass", "> 0"]),
    ("negative-mass", "length = 1.0\nmass = 0.3\n", "length = 1.0\nmass = -0.3\n", ["links[0].mass", "> 0"]),
    ("negative-inertia", "inertia = 0.025", "inertia = -0.025", ["links[0].inertia", ">= 0"]),
    ("negative-shared-stiffness", "k = 0.03", "k = -0.03", ["shared.k", ">= 0"]),
    ("negative-link-stiffness", 'stiffness = "k"', "stiffness = -0.03", ["links[2].stiffness", ">= 0"]),
    ("negative-shared-damping", "d = 0.05", "d = -0.05", ["shared.d", ">= 0"]),
    ("negative-link-damping", 'damping = "d"', "damping = -0.05", ["links[2].damping", ">= 0"]),
    ("negative-ee-mass", "end_effector_mass = 0.25", "end_effector_mass = -0.25", ["end_effector_mass", ">= 0"]),
    ("unknown-kind", 'kind = "soft"', 'kind = "elastic"', ["links[2].kind", "'elastic'", "'rigid'", "'soft'"]),
    ("unknown-joint", 'joint = "revolute"', 'joint = "prismatic"', ["links[0].joint", "'prismatic'", "'revolute'", "'fixed'"]),
    ("revolute-without-group", 'joint_group = "a1"\n', "", ["links[0].joint_group", "missing", "'a1'"]),
    ("soft-without-group", 'bending_group = "a2"\n', "", ["links[2].bending_group", "missing"]),
    ("unknown-group", 'joint_group = "a1"', 'joint_group = "a3"', ["links[0].joint_group", "'a3'", "'a1'", "'a2'"]),
    ("zero-gain", "a1 = 2.0", "a1 = 0.0", ["groups.a1", "> 0"]),
    ("negative-gain", "a2 = 0.1", "a2 = -0.1", ["groups.a2", "> 0"]),
    ("unknown-link-key", "inertia = 0.025\n", "inertia = 0.025\ncolour = \"red\"\n", ["links[0]", "colour", "allowed"]),
    ("unknown-top-key", "gravity = [0.0, 0.0]", "gravity = [0.0, 0.0]\ncolour = \"red\"", ["colour", "allowed"]),
    ("unknown-shared-name", 'stiffness = "k"', 'stiffness = "kk"', ["links[2].stiffness", "'kk'", "shared"]),
    ("string-length", "length = 1.0", 'length = "1.0"', ["links[0].length", "number"]),
    ("soft-without-stiffness", 'stiffness = "k"\n', "", ["links[2].stiffness", "missing"]),
    ("inertia-on-soft-link", 'stiffness = "k"\n', 'stiffness = "k"\ninertia = 0.1\n', ["links[2].inertia", "soft"]),
    ("gravity-wrong-length", "gravity = [0.0, 0.0]", "gravity = [0.0, 0.0, -9.81]", ["gravity"]),
    ("unused-group", "a2 = 0.1", "a2 = 0.1\na3 = 1.0", ["groups", "a3"]),
    ("not-toml", "[groups]", "[groups", ["not valid TOML"]),
]


@pytest.mark.parametrize("old, new, words", [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED])
def test_malformed_toml_names_file_and_field(tmp_path, old, new, words):
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    msg = str(exc.value)
    assert str(path) in msg, msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"


def test_missing_file_is_a_config_error(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="no such file") as exc:
        load_robot(path)
    assert str(path) in str(exc.value)


def test_scalar_gravity_is_a_config_error(tmp_path):
    """``gravity = 9.81`` (not a 2-vector) must be reported as a ConfigError naming the field."""
    path = _write_variant(tmp_path, "gravity = [0.0, 0.0]", "gravity = 9.81")
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    assert str(path) in str(exc.value) and "gravity" in str(exc.value)


def test_negative_base_motor_mass_is_rejected(tmp_path):
    """A negative motor mass is malformed even on link 1, whose (fixed) motor is ignored."""
    path = _write_variant(tmp_path, 'inertia = 0.025\njoint_group = "a1"', 'inertia = 0.025\nmotor_mass = -0.1\njoint_group = "a1"')
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    assert str(path) in str(exc.value) and "links[0].motor_mass" in str(exc.value)


def test_valid_variant_loads_with_its_values(tmp_path):
    """An edited but valid file loads, and the edits arrive in the robot (the loader reads values)."""
    text = PAPER_TOML.read_text().replace("k = 0.03", "k = 0.07").replace("gravity = [0.0, 0.0]", "gravity = [0.0, -9.81]")
    path = tmp_path / "ok.toml"
    path.write_text(text)
    robot = load_robot(path)
    assert float(robot.parameters()["k"]) == 0.07
    np.testing.assert_array_equal(np.asarray(robot.gravity), [0.0, -9.81])
    assert robot.structure.param_names == hj.paper_robot().structure.param_names


# ---------------------------------------------------------------------------------------------
# The model layer's imports
# ---------------------------------------------------------------------------------------------
# module -> the package modules it may import (one-way: each only from those listed before it)
MODEL_IMPORTS = {
    "_unrolled": set(),
    "builtin_robots": set(),
    "robot": {"builtin_robots"},
    "arc": {"_unrolled"},
    "kinematics": {"_arc_distance", "_unrolled", "arc", "robot"},
    "dynamics": {"_unrolled", "robot", "kinematics"},
    "parameters": {"_unrolled", "robot", "kinematics", "dynamics"},
    "solvers": {"_unrolled"},
    "_arc_distance": set(),
    "spatial_robot": {"builtin_robots", "robot"},
    "spatial_kinematics": {"_arc_distance", "spatial_robot"},
    "spatial_dynamics": {"dynamics", "spatial_kinematics", "spatial_robot"},
}


@pytest.mark.parametrize("module", list(MODEL_IMPORTS))
def test_model_layer_imports_are_one_way_and_at_module_level(module):
    """The model modules import only lower model modules, all at module level (no function-local
    import that would hide a cycle), and nothing from the control, closed-loop or config layers."""
    import ast

    path = Path(hj.__file__).parent / f"{module}.py"
    tree = ast.parse(path.read_text())
    top = set(tree.body)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            names = [node.module] if node.module else [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hyriso_jax"):
            names = [(node.module.split(".") + [""])[1] or a.name for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name.split(".")[1] for a in node.names if a.name.startswith("hyriso_jax.")]
        else:
            continue
        if names:
            assert node in top, f"{module}.py:{node.lineno}: function-local import of {names}"
        found.update(names)
    assert found <= MODEL_IMPORTS[module], f"{module} imports {sorted(found - MODEL_IMPORTS[module])}"
