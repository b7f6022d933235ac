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
from .references import AbstractReference, Circle, SetPoint, Waypoints, paper_circle, paper_lines
from .subtasks import AbstractSubtask, JointCentring, JointLimits, ObstacleAvoidance
from .disturbances import AbstractDisturbance, AbstractTipForce, ForceFunction, StepForce
from .controllers import (
    AbstractController,
    AbstractPassivityController,
    AdaptiveController,
    ControlInputs,
    ExactController,
    NominalController,
    ReferenceSignals,
    RobustController,
)
from .simulation import (
    STATUS,
    AbstractRunningCost,
    LoopTerms,
    Scenario,
    SolverConfig,
    Trajectory,
    resolve_solver,
    simulate,
    solve,
)
from .solvers import ESDIRK5, Adams, Rodas4, Tsit5
from .metrics import run_metrics
from .uncertainty import UncertaintyModel, make_uncertainty, sample_key
from .runner import RunConfig
from .batch import batch_metrics
from .programs import ProgramCache
from .sweep import SweepConfig, run_sweep
from .tune import GainSpec, Objective, OptimizerConfig, loss_and_grad, make_objective, make_problem, run_tuning
from .config import ConfigError, load_robot, load_run, load_sweep, load_tune, solver_config
from .xla_flags import enable_cpu_loop_kernels

__version__ = "0.1.0"
