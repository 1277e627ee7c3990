"""Sample-and-hold communication and the symbolic-block helpers."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from models.errors import IdseError
from systems.comm import (
    RateLatency,
    SampleAndHold,
    SymbolicBlock,
    add_sample_and_hold,
    gaussian_noise_expressions,
    initialize_holds,
    lcg_seeds,
)

T = 0.01


def ramp_through(block_factory, size: int, sample_times):
    """Outputs of a hold fed with u_i(t) = (i + 1) t, evaluated at ``sample_times``."""
    builder = DiagramBuilder()
    slopes = np.arange(1.0, size + 1.0)[:, None]
    ramp = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 10.0],
                                                                                 np.hstack([0 * slopes, 10 * slopes]))))
    hold = block_factory(builder)
    builder.Connect(ramp.get_output_port(), hold[0])
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sim = Simulator(diagram, ctx)
    out = []
    for t in sample_times:
        sim.AdvanceTo(t)
        port = hold[1]
        out.append(port.Eval(port.get_system().GetMyContextFromRoot(ctx)).copy())
    return np.array(out), slopes.ravel()


def mid_sample_times(k_max: int = 8):
    return (np.arange(2, k_max) + 0.5) * T


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_hold_output_over_kT_to_k1T_is_the_input_sampled_d_periods_earlier(delay):
    def factory(builder):
        h = builder.AddSystem(SampleAndHold(1, T, delay))
        return h.GetInputPort("u"), h.GetOutputPort("y")

    times = mid_sample_times()
    y, _ = ramp_through(factory, 1, times)
    expected = np.maximum(np.floor(times / T) - delay, 0) * T
    np.testing.assert_allclose(y[:, 0], expected, atol=1e-12)


def test_hold_is_step_like_between_samples():
    def factory(builder):
        h = builder.AddSystem(SampleAndHold(1, T, 0))
        return h.GetInputPort("u"), h.GetOutputPort("y")

    y, _ = ramp_through(factory, 1, [0.031, 0.035, 0.039])
    assert y[0, 0] == y[1, 0] == y[2, 0] == pytest.approx(0.03)


def test_per_channel_delays_are_applied_to_their_own_channels():
    def factory(builder):
        ports = add_sample_and_hold(builder, 3, T, [0, 2, 1])
        return ports.input("u"), ports.output("y")

    times = mid_sample_times()
    y, slopes = ramp_through(factory, 3, times)
    k = np.floor(times / T)
    for ch, d in enumerate([0, 2, 1]):
        np.testing.assert_allclose(y[:, ch], slopes[ch] * np.maximum(k - d, 0) * T, atol=1e-12)


def test_camera_rate_latency_rounds_66_ms_at_30_hz_to_two_frames():
    block = RateLatency(2, 30.0, 0.066)
    assert block.latency_frames == 2 and block.period == pytest.approx(1 / 30)


def test_hold_rejects_an_offset_with_a_delay():
    with pytest.raises(IdseError, match="offset"):
        SampleAndHold(2, T, 1, offset=0.003)


def test_generator_gives_deterministic_standard_normals():
    def draws(seed: int, count: int = 4000) -> np.ndarray:
        seeds = lcg_seeds(seed, 2)

        def build(u, x):
            normals, nxt = gaussian_noise_expressions(x, seeds)
            return [("n", normals)], nxt

        block = SymbolicBlock("noise", [("u", 1)], build, 2, 1.0)
        ctx = block.CreateDefaultContext()
        block.GetInputPort("u").FixValue(ctx, [0.0])
        out = []
        for _ in range(count):
            out.append(block.GetOutputPort("n").Eval(ctx).copy())
            ctx.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().get_value())
        return np.array(out).ravel()

    a, b, c = draws(7), draws(7), draws(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert abs(a.mean()) < 0.05 and a.std() == pytest.approx(1.0, abs=0.05)


def test_symbolic_block_select_reads_only_the_chosen_entries():
    def build(u, _x):
        return [("y", [2.0 * u["state"][0] + u["state"][1]])], None

    block = SymbolicBlock("pick", [("state", 5, [3, 1])], build)
    ctx = block.CreateDefaultContext()
    block.GetInputPort("state").FixValue(ctx, [10.0, 20.0, 30.0, 40.0, 50.0])
    assert block.GetOutputPort("y").Eval(ctx)[0] == 2.0 * 40.0 + 20.0


def test_constant_command_passes_a_hold_unchanged_after_the_delay():
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource([1.5, -2.0]))
    hold = builder.AddSystem(SampleAndHold(2, T, 1))
    builder.Connect(src.get_output_port(), hold.GetInputPort("u"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    Simulator(diagram, ctx).AdvanceTo(0.025)
    np.testing.assert_array_equal(hold.GetOutputPort("y").Eval(hold.GetMyContextFromRoot(ctx)), [1.5, -2.0])


def test_initialize_holds_starts_a_command_hold_and_an_encoder_at_the_given_pose():
    from systems.sensors import add_joint_encoder_leaves

    builder = DiagramBuilder()
    hold = builder.AddSystem(SampleAndHold(2, T, 1))
    builder.ExportInput(hold.GetInputPort("u"), "arm.command")
    builder.ExportOutput(hold.GetOutputPort("y"), "arm.command_held")
    src = builder.AddSystem(ConstantVectorSource([0.3, -0.2]))
    enc = add_joint_encoder_leaves(builder, 2, T, 1)
    builder.Connect(src.get_output_port(), enc.input("joint_position"))
    builder.ExportOutput(enc["position"], "arm.position_measured")
    builder.ExportOutput(enc["velocity_estimated"], "arm.velocity_estimated")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    diagram.GetInputPort("arm.command").FixValue(ctx, [0.0, 0.0])
    q0 = np.array([0.3, -0.2])
    initialize_holds(diagram, ctx, {"arm.command": q0, "arm.position_measured": q0})
    np.testing.assert_allclose(diagram.GetOutputPort("arm.command_held").Eval(ctx), q0)
    counts = np.rint(q0 * 4096 / (2 * np.pi))
    np.testing.assert_allclose(diagram.GetOutputPort("arm.position_measured").Eval(ctx), counts * 2 * np.pi / 4096)
    Simulator(diagram, ctx).AdvanceTo(0.035)
    np.testing.assert_array_equal(diagram.GetOutputPort("arm.velocity_estimated").Eval(ctx), [0.0, 0.0])
    with pytest.raises(IdseError, match="no port"):
        initialize_holds(diagram, ctx, {"nope": q0})
