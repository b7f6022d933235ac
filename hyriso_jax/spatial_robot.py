"""Spatial (3D) robot description: a serial chain of rigid links and constant-curvature soft
segments with two bending variables each.

A :class:`SpatialRobot` is, like the planar :class:`~hyriso_jax.robot.Robot`, an
``equinox.Module`` whose array leaves are the numeric parameters and whose static part is a
hashable :class:`SpatialStructure` (link kinds, joint types and axes, actuator groups, which
physical parameter each body uses): one compile serves every parameter value.

Conventions (the documentation's *Modelling conventions*, section *Spatial robots*):

* The base frame has +z up; at q = 0 every link points along +z.  Every link carries a frame
  whose third axis is the link's tangent at its base.
* A revolute joint turns the link about a unit ``axis`` given in the frame of the previous
  link's tip (the base frame for link 1) by its angle q, right-handed; a fixed joint does not turn.
* A soft segment bends by the vector ``(θx, θy)`` (curvature times length, in the frame of its
  base): its tip tangent turns by θ = ‖(θx, θy)‖ toward the direction ``(θx, θy, 0)``, with no
  twist.  It adds the two variables θx then θy, after its joint angle.
* Masses: a rigid link has mass m at its centroid and the inertia tensor ``diag(I, I, I_axial)``
  about it in its own frame (``I_axial`` absent: zero); a soft segment has its mass at the centre
  of its chord and no rotational inertia (the planar paper's augmented convention); motors sit at
  the revolute joints (the base motor is ignored), the end-effector mass at the tip.

The planar robot is the special case: :func:`spatial_from_planar` gives the spatial robot whose
revolute axes are all +y and whose soft segments bend in the x–z plane; at θy = 0 its model
restricted to :func:`planar_variables` is the planar model of the same robot, with the planar
(x, y) as the spatial (x, z).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import builtin_robots as _designs
from .robot import (
    JOINT_TYPES,
    LINK_KINDS,
    AbstractRobot,
    ChainStructure,
    ParamValue,
    Robot,
    RobotError,
    _add_soft_parameters,
    _check_finite,
    _check_number,
    _check_variables,
    _group_index,
    begin_chain,
    theta,
)

Number = float | int


@dataclasses.dataclass(frozen=True)
class SpatialLinkSpec:
    """User-facing description of one link of a spatial chain (numbers or names of shared
    parameters).

    ``axis`` (revolute joints only, required there): the joint's axis in the frame of the
    previous link's tip, 3 numbers, normalised here.  ``inertia`` (rigid links, required): the
    moment of inertia about any axis through the centroid normal to the link; ``axial_inertia``
    (rigid links, optional) the one about the link's own axis.  ``joint_group``: the actuator
    group of the joint (revolute only); ``bending_group``: the group of both bending variables
    (soft links only).  ``motor_mass``: the motor at this link's base joint (revolute only;
    ignored on link 1).  A soft segment's ``stiffness`` and ``damping`` act on θx and θy alike.
    """

    kind: str
    joint: str
    length: Number
    mass: ParamValue
    axis: Sequence[float] | None = None
    inertia: ParamValue | None = None
    axial_inertia: ParamValue | None = None
    stiffness: ParamValue | None = None
    damping: ParamValue | None = None
    motor_mass: ParamValue | None = None
    joint_group: str | None = None
    bending_group: str | None = None


@dataclasses.dataclass(frozen=True)
class SpatialStructure(ChainStructure):
    """The static (hashable) part of a spatial robot: what decides shapes and traced code.

    Index tuples hold ``-1`` where an entry does not exist; ``bend_var`` holds per link the q
    indices ``(θx, θy)`` of a soft segment, ``(-1, -1)`` for a rigid link; ``axes`` the unit
    joint axis per link (``(0, 0, 0)`` for a fixed joint).
    """

    name: str
    kinds: tuple[str, ...]
    joints: tuple[str, ...]
    axes: tuple[tuple[float, float, float], ...]
    joint_var: tuple[int, ...]
    bend_var: tuple[tuple[int, int], ...]
    var_group: tuple[int, ...]
    group_names: tuple[str, ...]
    param_names: tuple[str, ...]
    mass_idx: tuple[int, ...]
    inertia_idx: tuple[int, ...]  # per link: the transverse inertia I (-1 for soft links)
    axial_idx: tuple[int, ...]  # per link: the axial inertia (-1: none)
    motor_idx: tuple[int, ...]
    damping_idx: tuple[int, ...]
    stiffness_idx: tuple[int, ...]
    ee_idx: int

    def own_vars(self, link: int) -> tuple[int, ...]:
        """The q indices of ``link`` itself: its joint angle, then its θx, θy."""
        return tuple(v for v in (self.joint_var[link], *self.bend_var[link]) if v >= 0)

    def vars_before(self, link: int) -> tuple[int, ...]:
        """The q indices that move the base point (and base frame, before the joint) of ``link``."""
        return tuple(v for i in range(link) for v in self.own_vars(i))

    @functools.cached_property
    def point_bodies(self) -> tuple[tuple[str, int, int], ...]:
        """Point masses as ``(kind, link, param index)``, kind in {"motor", "link", "ee"}: the
        base point of ``link``, the rigid centroid or soft chord centre, the tip of the chain."""
        out = []
        for i in range(self.n_links):
            if self.motor_idx[i] >= 0:
                out.append(("motor", i, self.motor_idx[i]))
            out.append(("link", i, self.mass_idx[i]))
        if self.ee_idx >= 0:
            out.append(("ee", self.n_links - 1, self.ee_idx))
        return tuple(out)

    @functools.cached_property
    def rotation_bodies(self) -> tuple[tuple[int, int, int], ...]:
        """Rigid rotational inertias as ``(link, transverse param index, axial param index or -1)``."""
        return tuple((i, self.inertia_idx[i], self.axial_idx[i]) for i in range(self.n_links) if self.inertia_idx[i] >= 0)

    @functools.cached_property
    def on_base_axis(self) -> tuple[bool, ...]:
        """Per link: whether it and every link before it are rigid with fixed joints or revolute
        joints about ±z, so that the link lies on the base's z axis in every configuration (its
        centroid and tip never move, and it only turns about its own axis)."""
        out, ok = [], True
        for i in range(self.n_links):
            ok = ok and self.kinds[i] == "rigid" and (self.joints[i] == "fixed" or abs(self.axes[i][2]) == 1.0)
            out.append(ok)
        return tuple(out)

    @functools.cached_property
    def theta_layout(self) -> tuple[tuple[int, int], ...]:
        """Θ₂ entries as ``(param index, group index)``: φ / a_g for every group g whose rows φ
        reaches, in the order of ``param_names`` then of the groups; structural zeros left out
        (among them the masses and transverse inertias of links on the base's z axis,
        :attr:`on_base_axis`, which no motion moves)."""
        reach: dict[int, set[int]] = {k: set() for k in range(len(self.param_names))}
        still = self.on_base_axis
        for kind, link, k in self.point_bodies:
            if still[link - 1 if kind == "motor" else link]:  # a motor sits at the previous link's tip
                continue
            reach[k].update(self.vars_before(link) if kind == "motor" else self.vars_before(link) + self.own_vars(link))
        for link, k_transverse, k_axial in self.rotation_bodies:
            for k in (k_axial,) if still[link] else (k_transverse, k_axial):
                if k >= 0:
                    reach[k].update(self.vars_before(link) + self.own_vars(link))
        for i in range(self.n_links):
            for k in (self.damping_idx[i], self.stiffness_idx[i]):
                if k >= 0:
                    reach[k].update(self.bend_var[i])
        out = []
        for k in range(len(self.param_names)):
            out.extend((k, g) for g in sorted({self.var_group[j] for j in reach[k]}))
        return tuple(out)

    @functools.cached_property
    def soft_vars(self) -> tuple[int, ...]:
        """The bending variables, θx and θy of every soft segment in chain order."""
        return tuple(v for pair in self.bend_var for v in pair if v >= 0)


class SpatialRobot(AbstractRobot):
    """A spatial HyRiSo robot: static structure plus array parameters (all pytree leaves).

    Attributes:
        structure: static description (hashable; not a leaf).
        lengths: ``Float[Array, "n_links"]`` link lengths [m].
        values: ``Float[Array, "n_params"]`` physical parameters, named by ``structure.param_names``.
        gains: ``Float[Array, "n_groups"]`` actuator gains a_g (τ = A p).
        gravity: ``Float[Array, "3"]`` gravity vector [m/s²] in the base frame.
    """

    structure: SpatialStructure = eqx.field(static=True)
    lengths: Float[Array, " n_links"]
    values: Float[Array, " n_params"]
    gains: Float[Array, " n_groups"]
    gravity: Float[Array, " 3"]

    def describe(self) -> str:
        """A human-readable summary (links, joint axes, variables, parameters, Θ₂)."""
        s = self.structure
        lines = [f"spatial robot {s.name!r}: {s.n_links} links, α = {s.n_vars} configuration variables, β = {s.n_theta}"]
        for i in range(s.n_links):
            vs = []
            if s.joint_var[i] >= 0:
                axis = ", ".join(f"{a:g}" for a in s.axes[i])
                vs.append(f"q{s.joint_var[i] + 1}=joint about [{axis}][{s.group_names[s.var_group[s.joint_var[i]]]}]")
            for c, v in zip("xy", s.bend_var[i]):
                if v >= 0:
                    vs.append(f"q{v + 1}=bend θ{c}[{s.group_names[s.var_group[v]]}]")
            lines.append(f"  link {i + 1}: {s.kinds[i]:5s} {s.joints[i]:8s} L={float(self.lengths[i]):g}  {' '.join(vs)}")
        lines.append("  parameters: " + ", ".join(f"{k}={float(v):g}" for k, v in self.parameters().items()))
        lines.append(f"  gravity: {np.asarray(self.gravity).tolist()}")
        th = np.asarray(theta(self))
        lines.append("  Θ₂: " + ", ".join(f"{n}={v:g}" for n, v in zip(s.theta_names, th)))
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Building and validating
# ---------------------------------------------------------------------------------------------


def _check_axis(f: str, axis) -> tuple[float, float, float]:
    if isinstance(axis, (str, bytes)) or not hasattr(axis, "__len__") or len(axis) != 3:
        raise RobotError(f"{f}: expected 3 numbers [x, y, z] (the joint axis), got {axis!r}")
    a = np.array([_check_finite(f"{f}[{c}]", x) for c, x in enumerate(axis)])
    norm = float(np.linalg.norm(a))
    if norm < 1e-12:
        raise RobotError(f"{f}: must be a non-zero vector (the joint axis), got {list(axis)}")
    return tuple(float(x) for x in a / norm)


def _check_gravity(gravity) -> list[float]:
    if isinstance(gravity, (str, bytes)) or not hasattr(gravity, "__len__") or len(gravity) != 3:
        raise RobotError(f"gravity: expected 3 numbers [gx, gy, gz], got {gravity!r}")
    return [_check_finite(f"gravity[{i}]", g) for i, g in enumerate(gravity)]


def _check_link(f: str, ln: SpatialLinkSpec) -> None:
    if ln.kind not in LINK_KINDS:
        raise RobotError(f"{f}.kind: unknown link kind {ln.kind!r}; allowed: {list(LINK_KINDS)}")
    if ln.joint not in JOINT_TYPES:
        raise RobotError(f"{f}.joint: unknown joint type {ln.joint!r}; allowed: {list(JOINT_TYPES)}")
    if ln.joint == "fixed":
        for fld in ("axis", "joint_group", "motor_mass"):
            if getattr(ln, fld) is not None:
                raise RobotError(f"{f}.{fld}: a fixed joint has none; remove it or use joint = 'revolute'")
    elif ln.axis is None:
        raise RobotError(f"{f}.axis: missing; a revolute joint needs its axis, 3 numbers in the previous link's tip frame")
    if ln.kind == "soft":
        for fld in ("inertia", "axial_inertia"):
            if getattr(ln, fld) is not None:
                raise RobotError(f"{f}.{fld}: a soft segment's mass sits at its chord centre, without inertia; remove it")
    else:
        for fld in ("stiffness", "damping", "bending_group"):
            if getattr(ln, fld) is not None:
                raise RobotError(f"{f}.{fld}: only soft links have {fld}; remove it")
        if ln.inertia is None:
            raise RobotError(f"{f}.inertia: missing; a rigid link needs its transverse inertia about the centroid (>= 0)")


def make_spatial_robot(
    links: Sequence[SpatialLinkSpec],
    groups: Mapping[str, float],
    end_effector_mass: ParamValue | None = None,
    shared: Mapping[str, float] | None = None,
    gravity: Sequence[float] = (0.0, 0.0, 0.0),
    name: str = "spatial_robot",
) -> SpatialRobot:
    """Build and validate a :class:`SpatialRobot` from link descriptions.

    Args:
        links: the chain from the base.
        groups: actuator group name → gain a_g (> 0), in group order.
        end_effector_mass: m* at the tip (≥ 0), or None for none.
        shared: name → value of physical parameters several links refer to by name.
        gravity: the gravity vector in the base frame (default zero).
        name: a label.

    The entries of ``SpatialRobot.values`` are, in order: per link its motor mass, mass,
    inertia and axial inertia, then m*, then every soft segment's damping, then every soft
    segment's stiffness (a shared parameter at its first use only).

    Raises:
        RobotError: naming the offending field (``links[1].axis`` …) and what is allowed.
    """
    group_names, gains, table = begin_chain(links, groups, shared)
    grav = _check_gravity(gravity)
    kinds, joints, axes, lengths = [], [], [], []
    joint_var, bend_var, var_group = [], [], []
    motor_idx, mass_idx, inertia_idx, axial_idx = [], [], [], []
    for i, ln in enumerate(links):
        f = f"links[{i}]"
        _check_link(f, ln)
        kinds.append(ln.kind)
        joints.append(ln.joint)
        lengths.append(_check_number(f"{f}.length", ln.length, positive=True))
        if ln.joint == "revolute":
            axes.append(_check_axis(f"{f}.axis", ln.axis))
            var_group.append(_group_index(f"{f}.joint_group", ln.joint_group, group_names))
            joint_var.append(len(var_group) - 1)
        else:
            axes.append((0.0, 0.0, 0.0))
            joint_var.append(-1)
        if ln.kind == "soft":
            g = _group_index(f"{f}.bending_group", ln.bending_group, group_names)
            var_group.extend((g, g))
            bend_var.append((len(var_group) - 2, len(var_group) - 1))
        else:
            bend_var.append((-1, -1))
        if ln.motor_mass is None or i == 0:
            if ln.motor_mass is not None and not isinstance(ln.motor_mass, str):
                _check_number(f"{f}.motor_mass", ln.motor_mass, positive=False)
            motor_idx.append(-1)
        else:
            motor_idx.append(table.add(f"{f}.motor_mass", f"mm{i + 1}", ln.motor_mass, positive=False))
        mass_idx.append(table.add(f"{f}.mass", f"m{i + 1}", ln.mass, positive=True))
        rigid = ln.kind == "rigid"
        inertia_idx.append(table.add(f"{f}.inertia", f"I{i + 1}", ln.inertia, positive=False) if rigid else -1)
        has_axial = rigid and ln.axial_inertia is not None
        axial_idx.append(table.add(f"{f}.axial_inertia", f"Ia{i + 1}", ln.axial_inertia, positive=False)
                         if has_axial else -1)
    ee_idx = -1 if end_effector_mass is None else table.add("end_effector_mass", "m*", end_effector_mass, positive=False)
    damping_idx, stiffness_idx = _add_soft_parameters(links, table)
    table.check_complete()
    _check_variables(group_names, var_group)
    structure = SpatialStructure(
        name=name, kinds=tuple(kinds), joints=tuple(joints), axes=tuple(axes), joint_var=tuple(joint_var),
        bend_var=tuple(bend_var), var_group=tuple(var_group), group_names=group_names, param_names=tuple(table.names),
        mass_idx=tuple(mass_idx), inertia_idx=tuple(inertia_idx), axial_idx=tuple(axial_idx),
        motor_idx=tuple(motor_idx), damping_idx=tuple(damping_idx), stiffness_idx=tuple(stiffness_idx), ee_idx=ee_idx,
    )
    arr = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731  (float64 only under x64)
    return SpatialRobot(structure, arr(lengths), arr(table.values), arr(gains), arr(grav))


# ---------------------------------------------------------------------------------------------
# The planar robot as a special case
# ---------------------------------------------------------------------------------------------

_PLANE_NORMAL = (0.0, 1.0, 0.0)  # planar (x, y) = spatial (x, z); a planar angle turns about +y


def spatial_from_planar(robot: Robot) -> SpatialRobot:
    """The spatial robot of a planar one: every revolute axis +y (normal to the x–z plane), the
    same lengths, masses, inertias (as transverse inertias, no axial one), motors, stiffness,
    damping, groups and gains, the gravity ``(gx, gy)`` as ``(gx, 0, gy)``.

    At θy = 0 (every soft segment bending in the plane) its model on
    :func:`planar_variables` equals the planar model, with planar (x, y) = spatial (x, z).
    Planar soft links with ``mass_model = "arc"`` have no spatial counterpart (RobotError).
    """
    s = robot.structure
    if any(s.arc_mass):
        raise RobotError(f"robot {s.name!r}: soft links with mass_model = 'arc' have no spatial counterpart yet")
    values = np.asarray(robot.values, dtype=float)
    names = s.param_names
    # every parameter keeps its planar name and value, so Θ₂ entries match by name
    shared = dict(zip(names, values.tolist()))
    links = []
    for i in range(s.n_links):
        rigid = s.kinds[i] == "rigid"
        name_of = lambda k: names[k] if k >= 0 else None  # noqa: E731
        links.append(SpatialLinkSpec(
            kind=s.kinds[i], joint=s.joints[i], length=float(robot.lengths[i]), mass=names[s.mass_idx[i]],
            axis=_PLANE_NORMAL if s.joints[i] == "revolute" else None,
            inertia=name_of(s.inertia_idx[i]) if rigid else None,
            stiffness=name_of(s.stiffness_idx[i]), damping=name_of(s.damping_idx[i]),
            motor_mass=name_of(s.motor_idx[i]),
            joint_group=s.group_names[s.var_group[s.joint_var[i]]] if s.joint_var[i] >= 0 else None,
            bending_group=s.group_names[s.var_group[s.bend_var[i]]] if s.bend_var[i] >= 0 else None,
        ))
    gx, gy = np.asarray(robot.gravity, dtype=float).tolist()
    groups = dict(zip(s.group_names, np.asarray(robot.gains, dtype=float).tolist()))
    ee = names[s.ee_idx] if s.ee_idx >= 0 else None
    return make_spatial_robot(links, groups, ee, shared, (gx, 0.0, gy), name=f"{s.name}_spatial")


def planar_variables(structure: SpatialStructure) -> tuple[int, ...]:
    """The q indices of a spatial chain's in-plane variables, in the planar chain's q order: per
    link its joint angle, then θx (for :func:`spatial_from_planar`, the planar θ)."""
    return tuple(v for i in range(structure.n_links) for v in (structure.joint_var[i], structure.bend_var[i][0]) if v >= 0)


# ---------------------------------------------------------------------------------------------
# Built-in designs
# ---------------------------------------------------------------------------------------------


def spatial_2r2s_robot() -> SpatialRobot:
    """The spatial 2R2S robot (``configs/robots/spatial_2R2S.toml``): base yaw (axis z, with an
    axial inertia) and shoulder pitch (axis y) on rigid links of the paper robot's parameters,
    then two soft segments of the paper's with two bending variables each (α = 6); zero gravity."""
    d = _designs.design("spatial_2R2S")
    links = [SpatialLinkSpec(**ln) for ln in d["links"]]
    return make_spatial_robot(links, d["groups"], d.get("end_effector_mass"), d.get("shared"), d["gravity"],
                              name=d["name"])
