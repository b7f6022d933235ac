"""hyriso_jax: simulation and passivity-based task-space control of hybrid rigid-soft robots.

The names below are imported from their submodules on first use (PEP 562), so that importing the
package, or a light submodule such as :mod:`hyriso_jax.cli`, imports neither jax nor equinox
until a name that needs them is used.  ``from hyriso_jax import simulate``, ``hyriso_jax.simulate``
and ``hyriso_jax.runner`` (a submodule) work as for an eager import.
"""

from __future__ import annotations

import importlib
import importlib.util

__version__ = "0.2.0"  # 0.2: controllers, references, subtasks, disturbances and solvers as types

# The public names, per submodule (edit a submodule's list when its exports change).
_EXPORTS: dict[str, list[str]] = {
    "robot": ["AbstractRobot", "BUILTIN_ROBOTS", "ChainStructure", "LinkSpec", "Robot", "RobotError", "RobotStructure",
              "builtin_robot", "describe",
              "make_robot", "paper_robot", "rrrrss_robot", "rsrrss_robot", "stack_robots"],
    "kinematics": ["BodyKinematics", "ChainKinematics", "body_kinematics", "chain_kinematics", "body_points",
                   "chord_factor", "link_distances", "link_frames", "link_orientation", "link_point", "link_points", "tip_jacobian",
                   "tip_position"],
    "dynamics": ["actuator_gains", "actuator_matrix", "coriolis_matrix", "damping_matrix", "dynamics_terms",
                 "forward_dynamics", "gravity_vector", "inverse_dynamics", "kinetic_energy", "mass_matrix",
                 "parameter_forces", "potential_energy", "stiffness_matrix"],
    "parameters": ["regressor", "theta", "theta_names"],
    "references": ["AbstractReference", "Circle", "Helix", "SetPoint", "Waypoints", "paper_circle", "paper_lines"],
    "subtasks": ["AbstractSubtask", "JointCentring", "JointLimits", "ObstacleAvoidance"],
    "disturbances": ["AbstractDisturbance", "AbstractTipForce", "ForceFunction", "StepForce"],
    "controllers": ["AbstractController", "AbstractPassivityController", "AdaptiveController", "ControlInputs",
                    "ExactController", "NominalController", "ReferenceSignals", "RobustController"],
    "simulation": ["STATUS", "AbstractRunningCost", "LoopTerms", "Scenario", "SolverConfig", "Trajectory",
                   "resolve_solver", "simulate", "solve"],
    "solvers": ["ESDIRK5", "Adams", "Rodas4", "Tsit5"],
    "spatial_robot": ["SpatialLinkSpec", "SpatialRobot", "SpatialStructure", "make_spatial_robot", "planar_variables",
                      "spatial_2r2s_robot", "spatial_from_planar"],
    "spatial_kinematics": ["SpatialFrames"],
    "spatial_dynamics": ["spatial_regressor"],
    "plant": ["AbstractLoopModel", "loop_model"],
    "metrics": ["body_metrics", "run_metrics"],
    "uncertainty": ["UncertaintyModel", "make_uncertainty", "sample_key"],
    "runner": ["RunConfig"],
    "batch": ["batch_metrics"],
    "programs": ["ProgramCache"],
    "sweep": ["SweepConfig", "compute_chunk", "run_sweep"],
    "cluster": ["ClusterError", "cluster_client", "run_sweep_on_cluster"],
    "tune": ["GainSpec", "Objective", "OptimizerConfig", "loss_and_grad", "make_objective", "make_problem",
             "run_tuning"],
    "config": ["ConfigError", "load_robot", "load_run", "load_sweep", "load_tune", "solver_config"],
    "xla_flags": ["enable_cpu_loop_kernels"],
}

_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = [*_MODULE_OF, "__version__"]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is not None:
        value = getattr(importlib.import_module(f".{module}", __name__), name)
        globals()[name] = value  # later look-ups skip this function
        return value
    if not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule, e.g. hyriso_jax.runner
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
