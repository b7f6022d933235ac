"""hyriso_jax: simulation and passivity-based task-space control of hybrid rigid-soft robots."""

from .robot import (
    BUILTIN_ROBOTS,
    LinkSpec,
    Robot,
    RobotError,
    RobotStructure,
    builtin_robot,
    describe,
    make_robot,
    paper_robot,
    rrrrss_robot,
    rsrrss_robot,
    stack_robots,
)
from .kinematics import (
    BodyKinematics,
    body_kinematics,
    body_points,
    chord_factor,
    link_frames,
    link_orientation,
    link_point,
    link_points,
    tip_jacobian,
    tip_position,
)
from .dynamics import (
    actuator_gains,
    actuator_matrix,
    coriolis_matrix,
    damping_matrix,
    dynamics_terms,
    forward_dynamics,
    gravity_vector,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    stiffness_matrix,
)
from .regressor import parameter_forces, regressor, theta, theta_names

__version__ = "0.1.0"
