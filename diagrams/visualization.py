"""Meshcat drawing of a station's scene graph (the live view and the replay both use it)."""

from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.systems.framework import DiagramBuilder


def add_meshcat_visualizer(
    builder: DiagramBuilder, scene_graph: SceneGraph, meshcat: Meshcat, publish_period: float | None = None
) -> MeshcatVisualizer:
    """Add a MeshcatVisualizer of ``scene_graph``'s illustration geometry to ``builder``, drawing into ``meshcat``."""
    params = MeshcatVisualizerParams()
    if publish_period is not None:
        params.publish_period = publish_period
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
