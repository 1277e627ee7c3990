"""MultibodyPlant of the free-base arm, parsed from the same SDFormat text that ``idse model export`` writes."""

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from models.arm_sdf import BASE_JOINT, EE_FRAME, MODEL_NAME, arm_sdf
from models.configurations import active_joint_names
from models.parameters import ArmParameters


@dataclass
class ArmHandles:
    """Where things live in a finalized plant: the model instance, active joint names and state indices."""

    plant: MultibodyPlant
    instance: ModelInstanceIndex
    joint_names: list[str]
    """Active (unlocked) arm joints in chain order."""
    base_q: np.ndarray
    """Position indices of [x, y, yaw] of the planar base."""
    base_v: np.ndarray
    joint_q: np.ndarray
    """Position indices of the active arm joints, in ``joint_names`` order."""
    joint_v: np.ndarray

    @property
    def ee_frame(self):
        return self.plant.GetFrameByName(EE_FRAME, self.instance)

    @property
    def base_body(self):
        return self.plant.GetBodyByName("base", self.instance)

    def positions(self, base: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """Full plant position vector from base [x, y, yaw] and active joint angles."""
        q = np.zeros(self.plant.num_positions())
        q[self.base_q] = base
        q[self.joint_q] = joints
        return q

    def velocities(self, base: np.ndarray, joints: np.ndarray) -> np.ndarray:
        v = np.zeros(self.plant.num_velocities())
        v[self.base_v] = base
        v[self.joint_v] = joints
        return v


def add_arm(plant: MultibodyPlant, params: ArmParameters) -> ModelInstanceIndex:
    """Parse the arm of ``params`` into ``plant`` (not yet finalized)."""
    (instance,) = Parser(plant).AddModelsFromString(arm_sdf(params), "sdf")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.gravity])
    return instance


def arm_handles(plant: MultibodyPlant, params: ArmParameters) -> ArmHandles:
    """Index bookkeeping for a finalized plant holding the arm of ``params``."""
    instance = plant.GetModelInstanceByName(MODEL_NAME)
    base = plant.GetJointByName(BASE_JOINT, instance)
    names = active_joint_names(params)
    joints = [plant.GetJointByName(n, instance) for n in names]
    return ArmHandles(
        plant=plant,
        instance=instance,
        joint_names=names,
        base_q=np.arange(base.position_start(), base.position_start() + 3),
        base_v=np.arange(base.velocity_start(), base.velocity_start() + 3),
        joint_q=np.array([j.position_start() for j in joints], dtype=int),
        joint_v=np.array([j.velocity_start() for j in joints], dtype=int),
    )


def make_plant(params: ArmParameters, time_step: float = 0.0) -> ArmHandles:
    """A finalized stand-alone plant (no scene graph), for analysis and planning."""
    plant = MultibodyPlant(time_step)
    add_arm(plant, params)
    plant.Finalize()
    return arm_handles(plant, params)


def add_plant_to_builder(builder: DiagramBuilder, params: ArmParameters, time_step: float = 1e-3):
    """Plant and scene graph in ``builder``, finalized; returns (handles, scene_graph)."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    add_arm(plant, params)
    plant.Finalize()
    return arm_handles(plant, params), scene_graph
