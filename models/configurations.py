"""Named arm configurations (paper section 2.2) and loading of user parameter files."""

from __future__ import annotations

from pathlib import Path

from models.constraints import show, validate
from models.errors import IdseError
from models.parameters import JOINT_NAMES, ArmParameters, LockedJoint
from models.yamlio import load_typed

CONFIGURATIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "spatial6": ("all six joints active: spatial end-effector motion and concurrent base-arm control", ()),
    "planar3": (
        "joints 2, 4 and 6 locked in the fully extended pose of Fig. 2; joints 1, 3 and 5 parallel and vertical",
        ("joint2", "joint4", "joint6"),
    ),
    "case_study": (
        "paper section 5: only joints 1 and 3 active, the rest locked fully extended",
        ("joint2", "joint4", "joint5", "joint6"),
    ),
}


def configuration_names() -> list[str]:
    return list(CONFIGURATIONS)


def named_configuration(name: str) -> ArmParameters:
    """The Table 1 arm with the joints of configuration ``name`` locked at zero (fully extended)."""
    if name not in CONFIGURATIONS:
        raise IdseError(f"config: unknown configuration {show(name)} (known: {', '.join(CONFIGURATIONS)})")
    _, locked = CONFIGURATIONS[name]
    return ArmParameters(locked=[LockedJoint(name=j, angle=0.0) for j in locked])


def load_parameters(config: str | None = None, params_file: str | Path | None = None) -> ArmParameters:
    """The parameters of a named configuration, overridden by a YAML parameter file, validated."""
    params = named_configuration(config or "spatial6")
    if params_file is not None:
        if not str(params_file).strip():
            raise IdseError("params: empty parameter-file path")
        params = load_typed(params_file, ArmParameters, defaults=params, what="parameter file")
    validate_parameters(params)
    return params


def active_joint_names(params: ArmParameters) -> list[str]:
    locked = {lock.name for lock in params.locked}
    return [j for j in JOINT_NAMES if j not in locked]


def locked_angle(params: ArmParameters, joint: str) -> float | None:
    for lock in params.locked:
        if lock.name == joint:
            return lock.angle
    return None


def validate_parameters(params: ArmParameters) -> None:
    """Raise IdseError naming the first bad field: the constraints declared next to each field of
    ``models.parameters`` and their ``check_fields`` rules (``models.constraints``)."""
    validate(params)
