"""The built-in robot designs as data: one table per design, in the schema of the robot TOML
files (``configs/robots/*.toml``): ``name``, ``groups`` (name → gain a_g), ``shared`` (name →
value), ``end_effector_mass``, ``gravity`` and ``links`` (one table of :class:`~hyriso_jax.robot.LinkSpec`
fields per link, from the base).

:func:`hyriso_jax.robot.builtin_robot` builds them with :func:`~hyriso_jax.robot.make_robot`.
This module is plain data and imports nothing from the package, so the model layer can read it.

Known difference to the TOML files: the rigid inertias of RSRRSS are ``m L²/12`` computed in
floating point here (0.016000000000000004) and written as 0.016 in ``configs/robots/RSRRSS.toml``
(a relative difference of 2.2e-16); RRRRSS's ``0.25 · 0.6²/12`` is exactly the TOML's 0.0075.
"""

from __future__ import annotations

_K_D = {"k": 0.03, "d": 0.05}  # the paper's soft bending stiffness and damping, shared by every soft link


def _rigid(length, mass, inertia, joint_group, motor_mass=None) -> dict:
    return dict(kind="rigid", joint="revolute", length=length, mass=mass, inertia=inertia,
                motor_mass=motor_mass, joint_group=joint_group)


def _soft(joint, length, mass, bending_group, joint_group=None, motor_mass=None) -> dict:
    return dict(kind="soft", joint=joint, length=length, mass=mass, stiffness="k", damping="d",
                motor_mass=motor_mass, joint_group=joint_group, bending_group=bending_group)


# The paper's 2R2S robot of Sec. V-A with its true parameters (see ``robot.paper_robot``).
PAPER_2R2S = dict(
    name="paper_2R2S",
    groups={"a1": 2.0, "a2": 0.1},
    shared=dict(_K_D),
    end_effector_mass=0.25,
    gravity=(0.0, 0.0),
    links=[
        _rigid(1.0, 0.3, 0.025, "a1"),
        _rigid(1.0, 0.3, 0.025, "a1", motor_mass=0.1),
        _soft("fixed", 1.0, 0.51, "a2"),
        _soft("fixed", 1.0, 0.51, "a2"),
    ],
)

# Fig. 1(a): RSRRSS, every joint revolute and actuated (α = 9); our parameters (see ``robot.rsrrss_robot``).
_RSRRSS_I = 0.3 * 0.8**2 / 12
RSRRSS = dict(
    name="RSRRSS",
    groups={"motor": 2.0, "bend": 0.1},
    shared=dict(_K_D),
    end_effector_mass=0.2,
    gravity=(0.0, 0.0),
    links=[
        _rigid(0.8, 0.3, _RSRRSS_I, "motor"),
        _soft("revolute", 0.6, 0.3, "bend", joint_group="motor", motor_mass=0.1),
        _rigid(0.8, 0.3, _RSRRSS_I, "motor", motor_mass=0.1),
        _rigid(0.8, 0.3, _RSRRSS_I, "motor", motor_mass=0.1),
        _soft("revolute", 0.6, 0.3, "bend", joint_group="motor", motor_mass=0.1),
        _soft("revolute", 0.6, 0.3, "bend", joint_group="motor", motor_mass=0.1),
    ],
)

# Fig. 1(b): RRRRSS, four actuated revolute joints, fixed R-S and S-S joints (α = 6); our
# parameters (see ``robot.rrrrss_robot``).
_RRRRSS_I = 0.25 * 0.6**2 / 12
RRRRSS = dict(
    name="RRRRSS",
    groups={"motor": 2.0, "bend": 0.1},
    shared=dict(_K_D),
    end_effector_mass=0.2,
    gravity=(0.0, 0.0),
    links=[
        _rigid(0.6, 0.25, _RRRRSS_I, "motor"),
        _rigid(0.6, 0.25, _RRRRSS_I, "motor", motor_mass=0.1),
        _rigid(0.6, 0.25, _RRRRSS_I, "motor", motor_mass=0.1),
        _rigid(0.6, 0.25, _RRRRSS_I, "motor", motor_mass=0.1),
        _soft("fixed", 0.8, 0.4, "bend"),
        _soft("fixed", 0.8, 0.4, "bend"),
    ],
)

DESIGNS = {d["name"]: d for d in (PAPER_2R2S, RSRRSS, RRRRSS)}
