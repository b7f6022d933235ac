"""The closed loop's view of a robot: its kinematics and dynamics at one state, as the reference
signals, the controllers and the plant's dynamics consume them.

:func:`loop_model` gives the :class:`AbstractLoopModel` of a robot's type: the planar
:class:`~hyriso_jax.robot.Robot` (unrolled scalars, :mod:`hyriso_jax.kinematics` and
:mod:`hyriso_jax.dynamics`) or the spatial :class:`~hyriso_jax.spatial_robot.SpatialRobot`
(:mod:`hyriso_jax.spatial_kinematics`, :mod:`hyriso_jax.spatial_dynamics`).  A robot type of
your own joins the closed loop by subclassing :class:`AbstractLoopModel` (abstract or final, as equinox has it) and registering it:
``loop_model.register(MyRobot, lambda robot: MyLoopModel())``.

Every method takes the robot and works on lists of scalars (``hyriso_jax._unrolled``): ``q``,
``qd`` are ``n`` scalars, the tip ``d`` scalars (d = :attr:`AbstractLoopModel.task_dim`), its
Jacobian ``[d][n]``.
"""

import abc
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _unrolled as _u
from . import dynamics as _dyn
from . import kinematics as _kin
from . import spatial_dynamics as _sdyn
from . import spatial_kinematics as _skin
from .robot import Robot
from .spatial_robot import SpatialRobot


class AbstractLoopModel(eqx.Module):
    """What the closed loop needs of a robot type (no fields: one instance serves every robot of
    the type).  ``task_dim`` is d, the dimension of the tip position (the task space)."""

    task_dim: eqx.AbstractClassVar[int]

    @abc.abstractmethod
    def kinematics(self, robot, q: list, qd: list):
        """The kinematics at (q, q̇) that the other methods share (any pytree)."""

    @abc.abstractmethod
    def tip(self, robot, ck) -> tuple[list, list, list]:
        """``(x, J, J̇)``: the tip ``[d]``, its Jacobian ``[d][n]`` and J's time derivative along q̇."""

    @abc.abstractmethod
    def mass_and_bias(self, robot, ck, q: list, qd: list) -> tuple[list, list]:
        """``(M, b)``: M(q) ``[n][n]`` and the bias ``C q̇ + D q̇ + K q + G`` ``[n]`` (eq. 1)."""

    @abc.abstractmethod
    def parameter_forces(self, robot, ck, q: list, v: list, a: list) -> list:
        """``[n][n_params]``: W with ``W φ = M a + C(q, q̇) v + D v + K q + G`` (the regressor's
        columns before the division by the gains, :func:`hyriso_jax.parameters.regressor_unrolled`)."""

    @abc.abstractmethod
    def tip_jacobian(self, robot, q):
        """``(d, n)`` array: J(q) (for the terminal event on a singular Jacobian)."""

    @abc.abstractmethod
    def link_distances(self, robot, q, points):
        """``(n_links, m)`` array: the distance from each of the ``(m, d)`` points to each whole
        link, its centreline segment or arc (the whole-body clearance of the metrics)."""

    @abc.abstractmethod
    def robot_shape(self, robot, q):
        """``(n_links, k, d)`` array: points along every link, σ from 0 to 1 (for drawing)."""

    @abc.abstractmethod
    def link_points(self, robot, q, links: tuple[int, ...], sigmas):
        """``(k, d)`` array: the points at arc fractions ``sigmas`` (an array) of the static
        ``links`` (for the obstacle subtask and its distances)."""


class PlanarLoopModel(AbstractLoopModel):
    """The planar robot on unrolled scalars (the per-link chain kinematics)."""

    task_dim = 2

    def kinematics(self, robot, q, qd):
        return _kin.chain_kinematics(robot, q, qd)

    def tip(self, robot, ck):
        ones = np.ones(robot.structure.n_links)
        return (_kin.point_position(ck, ones), _kin.point_jacobian(ck, ones),
                _kin.point_jacobian(ck, ones, "Jdot"))

    def mass_and_bias(self, robot, ck, q, qd):
        return _dyn.mass_matrix_unrolled(robot, ck), _dyn.bias_unrolled(robot, ck, q, qd)

    def parameter_forces(self, robot, ck, q, v, a):
        return _dyn.parameter_forces_unrolled(robot, ck, q, v, a)

    def tip_jacobian(self, robot, q):
        return _kin.tip_jacobian(robot, q)

    def link_distances(self, robot, q, points):
        return _kin.link_distances(robot, q, points)

    def robot_shape(self, robot, q):
        return _kin.robot_shape(robot, q)

    def link_points(self, robot, q, links, sigmas):
        return _kin.link_points(robot, q, links, sigmas)


def _array(xs: list, like) -> jax.Array:
    return jnp.stack([jnp.zeros((), like.dtype) if _u.is_zero(x) else x for x in xs])


def _rows(A) -> list:
    return [_u.unstack(row) for row in A]


class SpatialLoopModel(AbstractLoopModel):
    """The spatial robot: its array-valued model, unstacked into scalars at the boundary."""

    task_dim = 3

    def kinematics(self, robot, q, qd):
        return _array(q, q[0]), _array(qd, q[0])

    def tip(self, robot, ck):
        q, qd = ck
        x = _skin.tip_position(robot, q)
        J, Jdot = jax.jvp(lambda q_: _skin.tip_jacobian(robot, q_), (q,), (qd,))
        return _u.unstack(x), _rows(J), _rows(Jdot)

    def mass_and_bias(self, robot, ck, q, qd):
        qa, qda = ck
        so = _sdyn.second_order(robot, qa)  # one pass serves M and the bias
        M = _sdyn.mass_matrix(robot, qa, so)
        bias = _sdyn.inverse_dynamics(robot, qa, qda, qda, jnp.zeros_like(qa), so)
        return _rows(M), _u.unstack(bias)

    def parameter_forces(self, robot, ck, q, v, a):
        qa, qda = ck
        return _rows(_sdyn.parameter_forces(robot, qa, qda, _array(v, qa), _array(a, qa)))

    def tip_jacobian(self, robot, q):
        return _skin.tip_jacobian(robot, q)

    def link_distances(self, robot, q, points):
        return _skin.link_distances(robot, q, points)

    def robot_shape(self, robot, q):
        return _skin.robot_shape(robot, q)

    def link_points(self, robot, q, links, sigmas):
        return _skin.link_points(robot, q, links, sigmas)


@functools.singledispatch
def loop_model(robot) -> AbstractLoopModel:
    """The :class:`AbstractLoopModel` of ``robot``'s type (register your own robot type with
    ``loop_model.register(MyRobot, lambda robot: MyLoopModel())``)."""
    raise TypeError(f"no closed-loop model for a {type(robot).__name__}; the closed loop takes a Robot or a "
                    "SpatialRobot, or a type registered with hyriso_jax.plant.loop_model.register")


_PLANAR, _SPATIAL = PlanarLoopModel(), SpatialLoopModel()
loop_model.register(Robot, lambda robot: _PLANAR)
loop_model.register(SpatialRobot, lambda robot: _SPATIAL)
