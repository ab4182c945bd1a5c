"""llmdr: LLM-driven deadlock detection and resolution for learned MAPF policies.

The public API is flat: import what you need from ``llmdr``.
"""

from llmdr.api import run_episode
from llmdr.detection import (
    DeadlockDetector,
    DeadlockGroup,
    Detection,
    DetectionWindow,
    ExecutionPlan,
    NoDetector,
    RuleDetector,
    build_window,
)
from llmdr.distances import DistanceTable, distance_field, distance_fields
from llmdr.env import Env, EnvSnapshot
from llmdr.errors import (
    IllegalMoveError,
    InstanceError,
    LlmdrError,
    MapFormatError,
    PolicyError,
    SolutionError,
    SwapConflictError,
    TrajectoryFormatError,
    VertexConflictError,
    WrongResultError,
)
from llmdr.generators import (
    corridor_share,
    maze_map,
    random_instance,
    random_map,
    staircase_map,
    street_map,
    warehouse_map,
)
from llmdr.grid import Grid, format_map, parse_map, read_map, write_map
from llmdr.instance import (
    Instance,
    InstanceSet,
    load_instance_set,
    lower_bound,
    make_instance,
    read_scen,
    validate_instance,
)
from llmdr.lacam import LacamResult
from llmdr.lacam import solve as lacam_solve
from llmdr.methods import LacamMethod
from llmdr.pibt import PibtPriorities, pibt_step
from llmdr.policies import GreedyPolicy, Policy
from llmdr.registry import make_detector, make_method, make_policy, register_detector, register_method, register_policy
from llmdr.results import EpisodeResult, RunConfig, Trajectory
from llmdr.runner import Episode, LlmdrMethod, rollout, run_with
from llmdr.strategies import Resolver, StrategizedPibt
from llmdr.types import ACTION_DELTAS, Action, Coord, Role, Strategy
from llmdr.validator import validate_paths, validate_trajectory, validate_trajectory_file

__version__ = "0.1.0"

__all__ = [
    "Action", "ACTION_DELTAS", "build_window", "Coord", "corridor_share", "DeadlockDetector", "DeadlockGroup",
    "Detection", "DetectionWindow", "distance_field", "distance_fields", "DistanceTable", "Env", "EnvSnapshot",
    "Episode", "EpisodeResult", "ExecutionPlan", "format_map", "GreedyPolicy", "Grid", "IllegalMoveError",
    "Instance", "InstanceError", "InstanceSet", "lacam_solve", "LacamMethod", "LacamResult", "LlmdrError",
    "LlmdrMethod", "load_instance_set", "lower_bound", "make_detector", "make_instance", "make_method",
    "make_policy", "MapFormatError", "maze_map", "NoDetector", "parse_map", "pibt_step", "PibtPriorities", "Policy",
    "PolicyError", "random_instance", "random_map", "read_map", "read_scen", "register_detector", "register_method",
    "register_policy", "Resolver", "Role", "rollout", "RuleDetector", "run_episode", "run_with", "RunConfig",
    "SolutionError", "staircase_map", "StrategizedPibt", "Strategy", "street_map", "SwapConflictError",
    "Trajectory", "TrajectoryFormatError", "validate_instance", "validate_paths", "validate_trajectory",
    "validate_trajectory_file", "VertexConflictError", "warehouse_map", "write_map", "WrongResultError",
]
