"""Block-diagram SVG: Graphviz renders the diagram, the file is XML with an <svg> root naming the systems."""

import shutil
import xml.etree.ElementTree as ET

import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Gain

from idse.report.diagram_svg import write_diagram_svg
from models.configurations import named_configuration
from models.errors import IdseError
from models.plant import add_plant_to_builder


def _diagram():
    builder = DiagramBuilder()
    add_plant_to_builder(builder, named_configuration("case_study"), 1e-3)
    src = builder.AddNamedSystem("command_source", ConstantVectorSource([1.0, 2.0]))
    gain = builder.AddNamedSystem("servo_gain", Gain(3.0, 2))
    builder.Connect(src.get_output_port(), gain.get_input_port())
    diagram = builder.Build()
    diagram.set_name("case_study_station")
    return diagram


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz dot not installed")
def test_svg_is_xml_with_svg_root_naming_the_systems(tmp_path):
    path = write_diagram_svg(_diagram(), tmp_path / "diagram.svg")
    root = ET.parse(path).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    text = path.read_text()
    for name in ("plant", "scene_graph", "command_source", "servo_gain", "case_study_station"):
        assert name in text
    assert [p.name for p in tmp_path.iterdir()] == ["diagram.svg"]


def test_missing_dot_is_a_one_line_error(tmp_path):
    with pytest.raises(IdseError, match="not found on PATH") as info:
        write_diagram_svg(_diagram(), tmp_path / "diagram.svg", dot="no-such-graphviz-dot")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "diagram.svg").exists()
