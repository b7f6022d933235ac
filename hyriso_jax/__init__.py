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
    ChainKinematics,
    body_kinematics,
    chain_kinematics,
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
    parameter_forces,
    potential_energy,
    stiffness_matrix,
)
from .parameters import regressor, theta, theta_names
from .references import Circle, Reference, SetPoint, Waypoints, paper_circle, paper_lines
from .subtasks import JointLimits, ObstacleAvoidance, Subtask
from .disturbances import ForceFunction, StepForce, TipForce
from .controllers import KINDS, Controller, make_controller, paper_controller
from .simulation import SOLVERS, STATUS, Scenario, SolverConfig, Trajectory, simulate, solver_for
from .solvers import ESDIRK5, Adams, Rodas4, Tsit5
from .metrics import run_metrics
from .uncertainty import UncertaintyModel, make_uncertainty, sample_key
from .batch import batch_metrics
from .programs import ProgramCache
from .sweep import run_sweep
from .tune import GainSpec, Objective, OptimizerConfig, loss_and_grad, make_objective, make_problem, run_tuning
from .config import ConfigError, load_robot, load_run, load_sweep, load_tune
from .xla_flags import enable_cpu_loop_kernels

__version__ = "0.1.0"
