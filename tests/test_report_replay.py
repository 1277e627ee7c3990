"""Meshcat replay: a recorded case-study run saved as a self-contained replay.html, served over loopback HTTP."""

import base64
import re
import urllib.request
from urllib.parse import urlparse

import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from idse.report.replay import (
    add_meshcat_visualizer,
    make_local_meshcat,
    serve_directory,
    serve_file_once,
    start_recording,
    write_replay_html,
)
from models.configurations import named_configuration
from models.errors import IdseError
from models.plant import add_plant_to_builder


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    meshcat, url = make_local_meshcat()
    builder = DiagramBuilder()
    handles, scene_graph = add_plant_to_builder(builder, named_configuration("case_study"), 1e-3)
    vis = add_meshcat_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = handles.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    handles.plant.SetVelocities(ctx, handles.velocities([0.0, 0.0, 0.0], [1.0, -1.0]))
    start_recording(vis)
    sim.AdvanceTo(0.2)
    out = tmp_path_factory.mktemp("replay")
    path = write_replay_html(vis, meshcat, out)
    return meshcat, url, path


def _data_blobs(html: str) -> list[bytes]:
    """The base64 data: URLs that StaticHtml inlines as Meshcat commands, decoded."""
    found = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [base64.b64decode(b) for b in found]


def test_live_meshcat_binds_localhost_and_answers_get(replay):
    _, url, _ = replay
    assert urlparse(url).hostname == "localhost"
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200


def test_replay_html_is_written_into_the_folder_without_temporaries(replay):
    _, _, path = replay
    assert path.name == "replay.html"
    assert [p.name for p in path.parent.iterdir()] == ["replay.html"]


def test_replay_html_loads_no_external_scripts_or_styles(replay):
    html = replay[2].read_text()
    assert "<script" in html
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.IGNORECASE)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?://", html, re.IGNORECASE)


def test_replay_html_contains_the_recorded_animation_of_the_arm(replay):
    blobs = _data_blobs(replay[2].read_text())
    animations = [b for b in blobs if b"set_animation" in b]
    assert len(animations) == 1
    assert b"/drake/visualizer/free_base_arm/link3" in animations[0]
    assert any(b"free_base_arm" in b and b"set_object" in b for b in blobs)


def test_served_replay_is_fetched_over_http_with_identical_bytes(replay):
    path = replay[2]
    with serve_directory(path.parent) as server:
        assert urlparse(server.url).hostname == "127.0.0.1"
        with urllib.request.urlopen(server.url_of("replay.html"), timeout=10) as r:
            assert r.status == 200
            assert r.read() == path.read_bytes()


def test_serve_file_once_answers_one_request(tmp_path):
    f = tmp_path / "page.html"
    f.write_text("<html>hi</html>")
    url = serve_file_once(f, timeout_s=10)
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200 and r.read() == b"<html>hi</html>"


def test_serving_a_missing_folder_is_a_one_line_error(tmp_path):
    with pytest.raises(IdseError, match="not a folder"):
        serve_directory(tmp_path / "nope")
