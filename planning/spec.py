"""Typed specs of a GJM joint-trajectory plan, loadable from YAML (no ``from __future__`` here: pydrake reads types).

Units are SI: metres, radians, seconds. Positions are in the world frame, whose origin is the table centre.
"""

import math
from dataclasses import dataclass, field

MODES = ("ee", "concurrent", "zero_disturbance")
EE_TASKS = ("auto", "xy", "xyz", "xy_yaw", "pose")
HOLD_BASE = ("yaw", "pose")
PATH_KINDS = ("line", "circle", "waypoints")
TIMINGS = ("quintic", "cubic")


@dataclass
class PathSpec:
    """End-effector path in the world frame; it always starts at the end-effector's initial position."""

    kind: str = "line"
    """line | circle | waypoints."""
    direction: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    """line: world direction (normalised here); 2 entries mean a horizontal direction."""
    length: float = 0.6
    """line: m along ``direction``."""
    end: list[float] = field(default_factory=list)
    """line: world end point [x, y] or [x, y, z]; when given it replaces direction and length."""
    center: list[float] = field(default_factory=list)
    """circle: world centre [x, y] of a horizontal circle through the start point."""
    sweep: float = math.pi
    """circle: swept angle in rad, counter-clockwise positive."""
    waypoints: list[list[float]] = field(default_factory=list)
    """waypoints: world points [x, y] or [x, y, z] visited after the start, stopping at each."""


@dataclass
class BaseReferenceSpec:
    """Base reference for the concurrent mode (Eq. 4): a displacement and rotation from the start pose."""

    displacement: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """m, world [dx, dy] over the run."""
    rotation: float = 0.0
    """rad, yaw change over the run."""


@dataclass
class PreviewSpec:
    """Thresholds of the feasibility preview."""

    singular_threshold: float = 0.02
    """Smallest singular value of the task GJM below which the plan counts as singular (m/rad for EE rows)."""
    speed_fraction: float = 1.0
    """Allowed joint speed as a fraction of each joint servo's no-load speed."""
    air_supply_s: float = 0.0
    """s of air-bearing operation; 0 (default) takes the base's ``air_supply_s`` from the arm parameters
    (paper: up to 2 minutes)."""


@dataclass
class TrajectorySpec:
    """A joint-trajectory plan: the task mode, the end-effector path and its timing, and the start state."""

    mode: str = "ee"
    """ee (Eq. 1/9: EE task, base uncontrolled) | concurrent (Eq. 4: EE point + base x, y, yaw) |
    zero_disturbance (EE task with the base yaw, or the whole base pose, held by the reaction null space)."""
    ee_task: str = "auto"
    """Controlled EE components: auto | xy | xyz | xy_yaw | pose. auto: ee mode xy (2 joints), xy_yaw (3),
    pose (6), xyz otherwise; concurrent xy (Eq. 4 with the EE point in xyz is structurally singular for this
    arm: the EE point lies on joint 6's roll axis, so joint 6 moves neither the EE point nor the base);
    zero_disturbance xy (3 joints or fewer) or xyz."""
    hold_base: str = "yaw"
    """zero_disturbance: what stays still, yaw | pose."""
    path: PathSpec = field(default_factory=PathSpec)
    duration_s: float = 15.0
    """s from start to end of the path."""
    timing: str = "quintic"
    """Timing law along the path: quintic (minimum jerk, zero velocity and acceleration at the ends) | cubic."""
    start_joints: dict[str, float] = field(default_factory=dict)
    """rad, initial angles of active joints by name; joints not named start at 0."""
    start_base: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Initial base pose [x, y, yaw] in the world (m, m, rad)."""
    initial_momentum: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """[Px, Py, Lz about the world origin] (kg m/s, kg m^2/s), conserved; zero means the system starts at rest.
    With momentum the base drifts, so the joints start moving at t = 0 to hold the EE on its path (the plan's
    first joint rates are then non-zero, and plan.base_v[0] is the base velocity the momentum implies)."""
    base: BaseReferenceSpec = field(default_factory=BaseReferenceSpec)
    """concurrent mode: the base reference."""
    correction_gain: float = 2.0
    """1/s; task-space correction toward the reference position added to the reference velocity."""
    dls_damping: float = 0.0
    """Damped-least-squares damping (same units as the GJM); 0 disables DLS. Used only where the smallest
    singular value falls below preview.singular_threshold, and reported."""
    sample_period_s: float = 0.001
    """s between rows of the output plan."""
    integration_step_s: float = 0.01
    """s, RK4 step of the GJM integration; samples in between are cubic Hermite interpolation."""
    preview: PreviewSpec = field(default_factory=PreviewSpec)


@dataclass
class SearchSpec:
    """A family of straight lines to scan: start joint grid x directions x lengths x durations."""

    start_joint_grid: dict[str, list[float]] = field(default_factory=dict)
    """rad values per active joint; unnamed joints take the base spec's start value."""
    directions_deg: list[float] = field(default_factory=lambda: [float(a) for a in range(0, 360, 30)])
    """Horizontal line directions in the world, deg from +x."""
    lengths: list[float] = field(default_factory=lambda: [0.6, 0.7, 0.8])
    """m."""
    durations_s: list[float] = field(default_factory=lambda: [15.0])
    """s."""
    min_travel: float = 0.6
    """m of EE travel a candidate needs to rank."""
    max_base_translation: float = 0.07
    """m; largest base translation a candidate may cause (the paper's 'minor but measurable' base motion:
    about 5 cm there, up to about the 7.3 cm CoM offset of this model)."""
    speed_fraction: float = 0.5
    """Joint speed allowed in the search as a fraction of no-load speed (headroom for the joint controller)."""
    singular_margin: float = 4.0
    """Search requires the smallest singular value above this multiple of preview.singular_threshold."""
    step_s: float = 0.05
    """s, coarse RK4 step used while scanning."""
    top: int = 5
    """How many candidates to report."""


@dataclass
class PlanScenario:
    """A plan file for ``idse plan``: configuration, optional parameter file, trajectory and search family."""

    config: str = "case_study"
    params_file: str = ""
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    search: SearchSpec = field(default_factory=SearchSpec)
