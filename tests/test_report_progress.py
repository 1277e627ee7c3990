"""Progress reporter: chunked simulation ends in the same state as one AdvanceTo and reports 100 %."""

import io

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from idse.report.progress import simulate_with_progress
from models.configurations import named_configuration
from models.plant import add_plant_to_builder


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _simulator() -> Simulator:
    builder = DiagramBuilder()
    handles, _ = add_plant_to_builder(builder, named_configuration("case_study"), 1e-3)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = handles.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    handles.plant.SetVelocities(ctx, handles.velocities([0.01, 0.0, 0.1], [1.5, -2.0]))
    sim.Initialize()
    return sim


def _state(sim: Simulator) -> np.ndarray:
    ctx = sim.get_context()
    return np.concatenate([ctx.get_discrete_state_vector().CopyToVector(), [ctx.get_time()]])


def test_chunked_run_ends_in_the_same_state_as_one_advance_to():
    plain = _simulator()
    plain.AdvanceTo(0.3)
    chunked = _simulator()
    out = io.StringIO()
    wall = simulate_with_progress(chunked, 0.3, stream=out, min_wall_s=0.0)
    assert wall > 0
    np.testing.assert_allclose(_state(chunked), _state(plain), rtol=0, atol=1e-12)
    assert np.linalg.norm(_state(plain)[:-1]) > 0.1  # the arm actually moved


def test_reported_line_reaches_100_percent_and_ends_with_newline():
    out = io.StringIO()
    simulate_with_progress(_simulator(), 0.1, stream=out, min_wall_s=0.0, chunks=10)
    text = out.getvalue()
    last = text.split("\r")[-1]
    assert "100%" in last and "t = 0.10 / 0.10 s" in last and "realtime x" in last
    assert text.endswith("\n") and text.count("\n") == 1


def test_short_run_on_a_non_terminal_stays_quiet():
    out = io.StringIO()
    simulate_with_progress(_simulator(), 0.05, stream=out, min_wall_s=1e9)
    assert out.getvalue() == ""


def test_terminal_gets_the_line_even_for_a_short_run():
    out = _Tty()
    simulate_with_progress(_simulator(), 0.05, stream=out, min_wall_s=1e9, chunks=5)
    assert out.getvalue().count("\r") == 5
    assert "100%" in out.getvalue()


class _Interrupting:
    """A simulator stand-in that is interrupted (Ctrl-C) on its third AdvanceTo."""

    def __init__(self, sim: Simulator) -> None:
        self.sim, self.calls = sim, 0

    def get_context(self):
        return self.sim.get_context()

    def AdvanceTo(self, t: float) -> None:
        self.calls += 1
        if self.calls == 3:
            raise KeyboardInterrupt
        self.sim.AdvanceTo(t)


def test_interrupted_run_ends_the_line():
    out = _Tty()
    with pytest.raises(KeyboardInterrupt):
        simulate_with_progress(_Interrupting(_simulator()), 0.1, stream=out, chunks=10)
    assert out.getvalue().endswith("\n") and out.getvalue().count("\r") == 2
