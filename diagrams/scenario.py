"""Scenarios: everything one simulation run needs, as typed dataclasses loaded with pydrake's yaml_load_typed.

The paper's case study (section 5) is the default. ``--set key=value`` overrides any field by its dotted path.
No ``from __future__ import annotations`` here: pydrake reads the real field types.
"""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from models.errors import IdseError
from models.parameters import BusParameters, CameraParameters, ImuParameters
from models.yamlio import dump_typed, loads_typed, parse_yaml_text
from planning.spec import PathSpec, TrajectorySpec
from tuning.criteria import TuningSpec

PLAN_SOURCES = ("offline", "gjm_online")


@dataclass
class GainSettings:
    """Joint gains in SI (V/rad, V/(rad s), V s/rad); empty lists mean 'use the tuner's result'."""

    kp: list[float] = field(default_factory=list)
    ki: list[float] = field(default_factory=list)
    kd: list[float] = field(default_factory=list)


@dataclass
class ControllerSettings:
    """Which control scheme runs, with which gains, fed by which reference source."""

    scheme: str = "firmware_pid"
    """firmware_pid (the tuned PID loaded onto the servos, as in the paper) | digital_pid (PC-side PID at the
    servo rate, voltage mode) | computed_torque (model-based, torque mode) | a user-registered scheme."""
    gains: GainSettings = field(default_factory=GainSettings)
    plugin: str = ""
    """A Python file (relative to the scenario) or module imported before the run; it adds user schemes with
    ``systems.controllers.register_controller(name, factory)``, then ``scheme: name`` selects one."""
    settings: dict[str, float] = field(default_factory=dict)
    """Keyword arguments of a user scheme's factory (built-in schemes take theirs from the fields here)."""
    period_s: float = 0.001
    """s; period of a PC-side digital controller (digital_pid, computed_torque)."""
    plan_source: str = "offline"
    """offline (the planned joint trajectory replayed by a TrajectorySource) | gjm_online (the GjmPlanner
    LeafSystem integrating the GJM in the loop)."""
    planner_period_s: float = 0.01
    """s; period of the online GJM planner."""
    computed_torque_kp: float = 100.0
    """1/s^2; computed-torque outer-loop stiffness (omega = 10 rad/s). With the 100 Hz bus and one sample of
    delay each way, 400 (omega = 20 rad/s) oscillates: 69 mm rms EE error on the case study against 1 mm."""
    computed_torque_kd: float = 20.0
    """1/s; computed-torque outer-loop damping (critical for kp = 100)."""


@dataclass
class InstrumentationSettings:
    """The instrumentation model of paper section 3.3; each part can be switched off to study its effect."""

    enabled: bool = True
    """False: ideal actuators and sensors (no hold, delay, quantization or noise)."""
    bus: BusParameters = field(default_factory=BusParameters)
    imu: ImuParameters = field(default_factory=ImuParameters)
    camera: CameraParameters = field(default_factory=CameraParameters)
    encoder_quantization: bool = True
    sensor_noise: bool = True


@dataclass
class OutputSettings:
    """What a run writes besides summary.json, log.csv, log.mat, scenario.yaml and the model file."""

    plots: bool = True
    replay: bool = True
    diagram_svg: bool = True
    log_period_s: float = 0.01
    """s between log rows."""


@dataclass
class Scenario:
    """One simulation run of the free-base arm."""

    name: str = "case_study"
    config: str = "case_study"
    """Named configuration (spatial6, planar3, case_study)."""
    params_file: str = ""
    """Optional YAML parameter file overriding the configuration's parameters (relative to the scenario)."""
    trajectory: TrajectorySpec = field(default_factory=lambda: case_study_trajectory())
    tuning: TuningSpec = field(default_factory=lambda: TuningSpec(inertia_model="free_base"))
    """PD design and PID tuner settings. ``free_base``: the effective joint inertia is that of the arm on the
    floating base (the Schur complement of the mass matrix), which is what the joint servos feel here."""
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    instrumentation: InstrumentationSettings = field(default_factory=InstrumentationSettings)
    plant_time_step_s: float = 0.001
    """s; discrete MultibodyPlant step."""
    settle_s: float = 2.0
    """s simulated after the trajectory ends."""
    duration_s: float = 0.0
    """s; 0 means trajectory duration plus settle_s. Shorter values cut the run (smoke tests)."""
    seed: int = 0
    """Seed of every random source (sensor noise, bias walk)."""
    outputs: OutputSettings = field(default_factory=OutputSettings)

    @property
    def end_time(self) -> float:
        return self.duration_s if self.duration_s > 0 else self.trajectory.duration_s + self.settle_s


def case_study_trajectory() -> TrajectorySpec:
    """The paper's section 5 line, the top of the stated search ``planning.default_case_study_search``."""
    from planning import default_case_study_trajectory

    return default_case_study_trajectory()


def validate_scenario(s: Scenario) -> None:
    """Raise IdseError naming the first field out of range (types are checked when loading)."""
    if s.controller.scheme not in _known_schemes():
        raise IdseError(f"controller.scheme: unknown scheme '{s.controller.scheme}' (known: "
                        f"{', '.join(_known_schemes())})")
    if s.controller.plan_source not in PLAN_SOURCES:
        raise IdseError(f"controller.plan_source: must be one of {', '.join(PLAN_SOURCES)}, got "
                        f"'{s.controller.plan_source}'")
    for name in ("period_s", "planner_period_s"):
        if not getattr(s.controller, name) > 0:
            raise IdseError(f"controller.{name}: must be positive, got {getattr(s.controller, name)}")
    for name in ("kp", "ki", "kd"):
        values = getattr(s.controller.gains, name)
        if any(not (math.isfinite(v) and v >= 0) for v in values):
            raise IdseError(f"controller.gains.{name}: gains must be zero or positive, got {values}")
    if not 0 < s.plant_time_step_s <= 0.01:
        raise IdseError(f"plant_time_step_s: must lie in (0, 0.01] s, got {s.plant_time_step_s}")
    if s.settle_s < 0:
        raise IdseError(f"settle_s: must be zero or positive, got {s.settle_s}")
    if s.duration_s < 0:
        raise IdseError(f"duration_s: must be zero or positive, got {s.duration_s}")
    if not s.outputs.log_period_s > 0:
        raise IdseError(f"outputs.log_period_s: must be positive, got {s.outputs.log_period_s}")
    bus = s.instrumentation.bus
    if not bus.period_s > 0:
        raise IdseError(f"instrumentation.bus.period_s: must be positive, got {bus.period_s}")
    for name in ("command_delay_samples", "measurement_delay_samples"):
        if getattr(bus, name) < 0:
            raise IdseError(f"instrumentation.bus.{name}: must be zero or positive, got {getattr(bus, name)}")
    cam = s.instrumentation.camera
    for name in ("rate_hz", "height", "horizontal_fov_deg"):
        if not getattr(cam, name) > 0:
            raise IdseError(f"instrumentation.camera.{name}: must be positive, got {getattr(cam, name)}")
    if cam.latency_s < 0:
        raise IdseError(f"instrumentation.camera.latency_s: must be zero or positive, got {cam.latency_s}")
    if not s.instrumentation.imu.rate_hz > 0:
        raise IdseError(f"instrumentation.imu.rate_hz: must be positive, got {s.instrumentation.imu.rate_hz}")
    if s.instrumentation.imu.delay_samples < 0:
        raise IdseError(f"instrumentation.imu.delay_samples: must be zero or positive, got "
                        f"{s.instrumentation.imu.delay_samples}")


def load_plugin(plugin: str) -> None:
    """Import a user's controller plugin (a .py file or a module name); failures are one-line IdseErrors."""
    import importlib
    import importlib.util

    try:
        if plugin.endswith(".py"):
            path = Path(plugin)
            if not path.is_file():
                raise IdseError(f"controller.plugin: no such file '{plugin}'")
            spec = importlib.util.spec_from_file_location(f"idse_plugin_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            importlib.import_module(plugin)
    except IdseError:
        raise
    except Exception as e:  # a user's code: report it in one line, whatever it raised
        raise IdseError(f"controller.plugin: importing '{plugin}' failed: {type(e).__name__}: {e}") from None


def _known_schemes() -> list[str]:
    from systems.controllers import CONTROLLER_SCHEMES

    return list(CONTROLLER_SCHEMES)


def _set_path(data: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = data
    for key in keys[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise IdseError(f"--set {dotted}: '{key}' is not a mapping")
        node = child
    node[keys[-1]] = value


def apply_overrides(text: str, overrides: list[str], source: str) -> str:
    """YAML text with each ``key.path=value`` override applied (the value parsed as YAML)."""
    data = parse_yaml_text(text, source) or {}
    if not isinstance(data, dict):
        raise IdseError(f"{source}: a scenario must be a mapping")
    for item in overrides:
        if "=" not in item:
            raise IdseError(f"--set: expected key=value, got '{item}'")
        key, raw = item.split("=", 1)
        if not key.strip():
            raise IdseError(f"--set: empty key in '{item}'")
        _set_path(data, key.strip(), parse_yaml_text(raw, f"--set {key}"))
    return yaml.safe_dump(data)


def is_simulation_scenario(data, other_schema: type) -> bool:
    """Whether parsed YAML ``data`` reads as a simulation Scenario rather than as ``other_schema`` (a command's own
    file format): every key is a Scenario field and at least one is not a field of ``other_schema``."""
    if not isinstance(data, dict) or not data:
        return False
    keys = set(data)
    return keys <= {f.name for f in dataclasses.fields(Scenario)} and not keys <= {
        f.name for f in dataclasses.fields(other_schema)}


def load_scenario(path: str | Path | None = None, overrides: list[str] | None = None) -> Scenario:
    """The scenario from a YAML file (or the case-study default), with ``--set`` overrides, validated."""
    if path is None:
        text, source, base_dir = "{}", "scenario", Path.cwd()
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise IdseError(f"{p}: cannot read scenario ({e.strerror})") from None
        source, base_dir = str(p), p.parent
    text = apply_overrides(text, overrides or [], source)
    scenario = loads_typed(text, Scenario, defaults=Scenario(), source=source)
    if scenario.params_file and not Path(scenario.params_file).is_absolute():
        scenario.params_file = str((base_dir / scenario.params_file).resolve())
    if scenario.controller.plugin:
        plugin = scenario.controller.plugin
        if plugin.endswith(".py") and not Path(plugin).is_absolute():
            scenario.controller.plugin = str((base_dir / plugin).resolve())
        load_plugin(scenario.controller.plugin)
    validate_scenario(scenario)
    return scenario


def scenario_yaml(scenario: Scenario) -> str:
    """The resolved scenario as YAML that ``load_scenario`` reads back to the same run."""
    return dump_typed(scenario)


__all__ = [
    "ControllerSettings", "GainSettings", "InstrumentationSettings", "OutputSettings", "PathSpec", "Scenario",
    "TrajectorySpec", "TuningSpec", "case_study_trajectory", "load_scenario", "scenario_yaml", "validate_scenario",
]
