"""A replay station: the sim station (the same plant, servo firmware and motor models a simulation runs) driven by
a run's logged ``arm.command`` instead of the controller, from the run's logged start state.

``smooth`` builds the same station with the servo firmware's rounding to whole encoder counts left out: the fit
differentiates that one (see ``idse.identify.fit``), while residuals always come from the real, rounding one.

The commands enter as a zero-order hold at the logged rows (one per bus cycle), so the station's command hold
samples at t_k exactly the command the run's bus cycle sent at t_k: with the run's own model and a simulation
run, the replay reproduces its log (``tests/test_identify_replay.py``). Context parameters (base inertia and CoM,
joint damping, dry friction) are set per rollout on one built diagram; the rest (motor constants, bus delays,
the commands themselves) is the build.
"""

import copy
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from diagrams.closed_loop import PortSet
from diagrams.scenario import ModelErrorSettings, Scenario
from diagrams.sim_station import add_sim_station
from idse.identify.runs import RunData
from models.errors import IdseError
from models.parameters import ArmParameters, ServoRegisters


@dataclass
class Prediction:
    """What a replay gives at the run's rows: true joint angles (rows x n), base pose (rows x 3: x, y, yaw) and
    motor current (rows x n); ``base_estimate`` (rows x 3, or None without an estimator) is what the base
    estimator reports on the noise-free IMU and camera models of that motion."""

    q: np.ndarray
    base: np.ndarray
    current: np.ndarray
    base_estimate: np.ndarray | None = None


def replay_scenario(scenario: Scenario, delays: dict[str, int], end_s: float) -> Scenario:
    """The run's scenario as the replay simulates it: no sensor noise (the prediction is the noise-free model),
    the measurement-model camera without its pixel rounding (the expected frame), no model errors (the parameters
    fitted are the model), the given bus delays."""
    s = copy.deepcopy(scenario)
    s.instrumentation.sensor_noise = False
    s.instrumentation.camera.mode = "model"
    s.instrumentation.camera.pixel_rounding = False
    s.model_errors = ModelErrorSettings()
    bus = s.instrumentation.bus
    bus.command_delay_samples = int(delays.get("command_delay_samples", bus.command_delay_samples))
    bus.measurement_delay_samples = int(delays.get("measurement_delay_samples", bus.measurement_delay_samples))
    s.outputs.log_period_s = bus.period_s
    s.duration_s = end_s
    s.outputs.plots = s.outputs.replay = s.outputs.diagram_svg = False
    return s


class Replay:
    """One run's replay diagram for one structural model (``params`` with its motor constants, ``delays``)."""

    def __init__(self, run: RunData, params: ArmParameters, delays: dict[str, int], smooth: bool = False) -> None:
        from models.parameters import servoed_joints
        from systems.torque_source import joint_split

        self._servoed = joint_split(params, run.joints)[0]  # the others are driven by their logged torques (N m)
        self._servoed_names = list(servoed_joints(params, run.joints))
        self.run, self.params, self.smooth = run, params, smooth
        self.scenario = replay_scenario(run.scenario, delays, float(run.t[-1]))
        registers = run.firmware_registers
        builder = DiagramBuilder()
        ports = PortSet(builder, flat=True)
        self.station = add_sim_station(builder, ports, self.scenario, params, run.command_mode, registers,
                                       friction_in_context=True, firmware_rounding=not smooth)
        if self.station.handles.joint_names != run.joints:
            raise IdseError(f"{run.path}: the model's active joints {self.station.handles.joint_names} differ from "
                            f"the log's {run.joints}")
        period = self.scenario.instrumentation.bus.period_s
        breaks = np.append(run.t, run.t[-1] + period)  # the last row's command holds past the end too
        samples = np.hstack([run.commands.T, run.commands[-1:].T])
        self.source = builder.AddNamedSystem("logged_commands",
                                             TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, samples)))
        for port in ports.inputs["arm.command"]:
            builder.Connect(self.source.get_output_port(), port)
        self.ports = ports
        self.diagram = builder.Build()
        self.diagram.set_name(f"replay_{run.name}")
        plant = self.station.plant
        self._built_damping = {j: plant.GetJointByName(j).default_damping() for j in run.joints}
        self._built_viscous = {j: params.joints[j].viscous_friction for j in run.joints}
        from systems.motor import servos_for_joints

        self.servos = servos_for_joints(params, self._servoed_names)

    def simulate(self, params: ArmParameters) -> Prediction:
        """Replay the run with the context parameters of ``params`` (same structure as the build)."""
        from diagrams.failures import engine_guard

        run, station = self.run, self.station
        plant, handles = station.plant, station.handles
        simulator = Simulator(self.diagram)
        root = simulator.get_mutable_context()
        root.SetTime(float(run.t[0]))
        pctx = plant.GetMyMutableContextFromRoot(root)
        self._set_parameters(params, root, pctx)
        base0, q0, qd0 = run.start_state()
        plant.SetPositions(pctx, handles.positions(base0, q0))
        plant.SetVelocities(pctx, handles.velocities(self._base_velocity(pctx, base0, qd0), qd0))
        self._start_holds(root, q0)
        if run.kind == "hardware" and run.command_mode == "position":
            self._hold_firmware(root, pctx, q0)
        self._start_estimator(root, base0, q0)
        with engine_guard(self.scenario, f"the replay of {run.path}", simulator):
            simulator.Initialize()
            simulator.AdvanceTo(float(run.t[-1]))
        data = station.truth_log.FindLog(simulator.get_context())
        prediction = self._at_rows(data.sample_times(), data.data())
        if station.estimator is not None and station.estimator_log is not None:
            prediction.base_estimate = self._estimate_at_rows(*station.estimator.log_data(simulator.get_context()))
        return prediction

    # --- pieces -----------------------------------------------------------------------------------------------

    def _set_parameters(self, params: ArmParameters, root, pctx) -> None:
        from pydrake.multibody.tree import RotationalInertia, SpatialInertia

        from idse.identify.names import base_from_parameters
        from systems.friction import friction_values

        b = params.base
        if base_from_parameters(params):  # else the base is a robot file's link, with the file's inertia
            try:
                inertia = RotationalInertia(b.inertia_xx, b.inertia_xx, b.inertia_zz)
                spatial = SpatialInertia.MakeFromCentralInertia(
                    b.mass, np.array([b.com_offset[0], b.com_offset[1], 0.0]), inertia)
                self.station.handles.base_body.SetSpatialInertiaInBodyFrame(pctx, spatial)
            except RuntimeError as e:  # not a physically valid body (e.g. the triangle inequality of its moments)
                raise IdseError(f"base: mass {b.mass!r} kg, inertia_zz {b.inertia_zz!r} kg m^2: "
                                f"{str(e).splitlines()[0]}") from None
        plant = self.station.plant
        for j in self.run.joints:
            visc = params.joints[j].viscous_friction
            plant.GetJointByName(j).SetDamping(pctx, self._built_damping[j] - self._built_viscous[j] + visc)
        source = self.station.friction_source
        value = friction_values(params, self._servoed_names).ravel()  # the servos' own
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(root)).SetFromVector(value)

    def _base_velocity(self, pctx, base0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """Base velocity from the conserved momentum (``trajectory.initial_momentum``, zero: at rest) at the start
        joint rates: M_bb vb + M_bm qd = h_B (``systems.gjm``)."""
        plant, h = self.station.plant, self.station.handles
        momentum = np.asarray(self.scenario.trajectory.initial_momentum, dtype=float)
        if not np.any(qd0) and not np.any(momentum):
            return np.zeros(3)
        m = plant.CalcMassMatrix(pctx)
        mbb, mbm = m[np.ix_(h.base_v, h.base_v)], m[np.ix_(h.base_v, h.joint_v)]
        px, py, lz = momentum
        hb = np.array([px, py, lz - (base0[0] * py - base0[1] * px)])
        return np.linalg.solve(mbb, hb - mbm @ qd0)

    def _start_holds(self, root, q0: np.ndarray) -> None:
        """The bus holds at the start as a simulation starts them (measurement at q0; a position command at the
        first logged command)."""
        from systems.comm import initialize_holds_at_ports

        if not self.scenario.instrumentation.enabled:
            return
        values = {"arm.position_measured": q0}
        if self.run.command_mode == "position":
            values["arm.command"] = self.run.commands[0]
        ports = self.ports
        inputs = [(p, values[name]) for name in values if name in ports.inputs for p in ports.inputs[name]]
        outputs = [(ports.outputs[name], values[name]) for name in values if name in ports.outputs]
        initialize_holds_at_ports(self.diagram, root, inputs, outputs)

    def _hold_firmware(self, root, pctx, q0: np.ndarray) -> None:
        """A run on hardware starts with servos that have held the start pose: their firmware state is the
        steady hold against gravity at the first command (``systems.servo.holding_state``)."""
        from systems.servo import holding_state

        plant, h = self.station.plant, self.station.handles
        load = -plant.CalcGravityGeneralizedForces(pctx)[h.joint_v]
        regs = [ServoRegisters(p_gain=int(p), i_gain=int(i), d_gain=int(d))
                for p, i, d in self.run.firmware_registers]
        k = self._servoed
        state = holding_state(self.servos, regs, q0[k], self.run.commands[0][k], load[k])
        servos = self.diagram.GetSubsystemByName("servos")
        servos.GetMyMutableContextFromRoot(root).SetDiscreteState(state)

    def _start_estimator(self, root, base0: np.ndarray, q0: np.ndarray) -> None:
        """The base estimator started as a simulation starts it: from its stationary window (noise-free) at the
        replay's start pose, counting the yaw from the start yaw. The window does not depend on the fitted
        parameters (the arm is at rest), so it is computed once."""
        from diagrams.estimator import simulated_calibration, start_estimator

        estimator = self.station.estimator
        if estimator is None:
            return
        if not hasattr(self, "_calibration"):
            self._calibration = simulated_calibration(self, self.scenario, self.params, base0, q0)
        start_estimator(estimator, root, self._calibration, float(base0[2]))

    def _estimate_at_rows(self, times: np.ndarray, data: np.ndarray) -> np.ndarray:
        """The estimator's pose (rows x 3) at the run's row times, as a run's log computes it from the estimator's
        logger (``diagrams.estimator.estimate_columns``)."""
        from diagrams.estimator import ESTIMATE_ROWS
        from systems.base_filter import propagate

        estimator = self.station.estimator
        timing = estimator.timing
        period = self.scenario.instrumentation.bus.period_s
        index = np.clip(np.rint((self.run.t - times[0]) / period).astype(int), 0, len(times) - 1)
        data = np.asarray(data, float)[:, index]
        pose, _ = propagate(data[ESTIMATE_ROWS["anchor"]].T, data[ESTIMATE_ROWS["head"]].T, estimator.noise,
                            timing.bus_period, timing.register_lag, timing.output_lead)
        return pose

    def _at_rows(self, times: np.ndarray, data: np.ndarray) -> Prediction:
        """The truth log's samples at the run's row times (both at multiples of the bus period)."""
        handles = self.station.handles
        plant = handles.plant
        nq, nx = plant.num_positions(), plant.num_positions() + plant.num_velocities()
        n = len(self.run.joints)
        period = self.scenario.instrumentation.bus.period_s
        index = np.rint((self.run.t - times[0]) / period).astype(int)
        index = np.clip(index, 0, len(times) - 1)
        x = data[:, index]
        q = x[handles.joint_q].T
        base = x[handles.base_q].T
        current = data[nx + n:nx + 2 * n, index].T
        del nq
        return Prediction(q=q, base=base, current=current)
