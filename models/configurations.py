"""Named arm configurations (paper section 2.2) and loading of user parameter files."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from models.errors import IdseError
from models.parameters import (
    JOINT_NAMES,
    LINK_NAMES,
    LOCKED_SERVO_BEHAVIOURS,
    ArmParameters,
    LockedJoint,
    servo_catalog,
    servo_ids,
)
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
        raise IdseError(f"config: unknown configuration '{name}' (known: {', '.join(CONFIGURATIONS)})")
    _, locked = CONFIGURATIONS[name]
    return ArmParameters(locked=[LockedJoint(name=j, angle=0.0) for j in locked])


def load_parameters(config: str | None = None, params_file: str | Path | None = None) -> ArmParameters:
    """The parameters of a named configuration, overridden by a YAML parameter file, validated."""
    params = named_configuration(config or "spatial6")
    if params_file is not None:
        params = load_typed(Path(params_file), ArmParameters, defaults=params)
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
    """Raise IdseError naming the first bad field; physical values must be positive and locks in range."""

    def positive(path: str, value: float) -> None:
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise IdseError(f"{path}: must be a positive number, got {value!r}")

    def non_negative(path: str, value: float) -> None:
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise IdseError(f"{path}: must be zero or positive, got {value!r}")

    for f in dataclasses.fields(params.base):
        value = getattr(params.base, f.name)
        positive(f"base.{f.name}", value)
    if params.base.com_height >= params.base.height:
        raise IdseError(
            f"base.com_height: must be below base.height ({params.base.height}), got {params.base.com_height}"
        )
    positive("gravity", params.gravity)
    positive("table.size_x", params.table.size_x)
    positive("table.size_y", params.table.size_y)
    positive("table.thickness", params.table.thickness)
    for i, link in enumerate(params.links):
        positive(f"links[{i}].length", link.length)
        positive(f"links[{i}].mass", link.mass)
        positive(f"links[{i}].width", link.width)
        if not 0.0 <= link.com_fraction <= 1.0:
            raise IdseError(f"links[{i}].com_fraction: must lie in [0, 1], got {link.com_fraction}")
    if len(params.links) != 6:
        raise IdseError(f"links: the arm has 6 links, got {len(params.links)}")
    catalog = servo_catalog()
    for i, joint in enumerate(params.joints):
        if not joint.lower_limit < joint.upper_limit:
            raise IdseError(f"joints[{i}].lower_limit: must be below upper_limit, got {joint.lower_limit}")
        if joint.servo not in catalog:
            raise IdseError(f"joints[{i}].servo: unknown servo '{joint.servo}' (known: {', '.join(catalog)})")
        non_negative(f"joints[{i}].viscous_friction", joint.viscous_friction)
        if not (joint.servo_id == 0 or 1 <= joint.servo_id <= 253):
            raise IdseError(f"joints[{i}].servo_id: must be a bus ID in 1..253 (0: joint i on ID i), got "
                            f"{joint.servo_id}")
        if joint.when_locked not in LOCKED_SERVO_BEHAVIOURS:
            raise IdseError(f"joints[{i}].when_locked: must be one of {', '.join(LOCKED_SERVO_BEHAVIOURS)}, got "
                            f"'{joint.when_locked}'")
    if len(params.joints) != 6:
        raise IdseError(f"joints: the arm has 6 joints, got {len(params.joints)}")
    ids = servo_ids(params)
    if len(set(ids.values())) != len(ids):
        dup = sorted({i for i in ids.values() if list(ids.values()).count(i) > 1})
        raise IdseError(f"joints: servo_id {dup[0]} is given to more than one joint ({ids})")
    for i, ballast in enumerate(params.ballast):
        if ballast.link not in LINK_NAMES:
            raise IdseError(f"ballast[{i}].link: unknown link '{ballast.link}' (known: {', '.join(LINK_NAMES)})")
        positive(f"ballast[{i}].mass", ballast.mass)
        if not 0.0 <= ballast.position <= 1.0:
            raise IdseError(f"ballast[{i}].position: must lie in [0, 1], got {ballast.position}")
    seen: set[str] = set()
    for i, lock in enumerate(params.locked):
        if lock.name not in JOINT_NAMES:
            raise IdseError(f"locked[{i}].name: unknown joint '{lock.name}' (known: {', '.join(JOINT_NAMES)})")
        if lock.name in seen:
            raise IdseError(f"locked[{i}].name: joint '{lock.name}' is locked twice")
        seen.add(lock.name)
        joint = params.joints[JOINT_NAMES.index(lock.name)]
        if not joint.lower_limit <= lock.angle <= joint.upper_limit:
            raise IdseError(
                f"locked[{i}].angle: {lock.angle} rad is outside the limits of {lock.name} "
                f"[{joint.lower_limit:.4f}, {joint.upper_limit:.4f}]"
            )
    if len(seen) == 6:
        raise IdseError("locked: all six joints are locked; at least one must stay active")
