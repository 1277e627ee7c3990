"""Start-up of the servo bus before a run: every servo present with the expected model, its configuration checked
(and with ``--configure`` written: ``servo_config``), the registers the firmware scheme needs written and read
back, the bus cycle measured against the period, the start pose checked, goals set to the present pose, torque on.

Anything wrong here stops before torque goes on, as a one-line ``IdseError`` naming the servo and register.
Torque mode is entered in the safe order: goal torque 0 first, then the mode, read back.
"""

import math

import numpy as np

from hardware_interface.bus_system import (
    Measurement,
    ServoLayout,
    measurement_from_raw,
)
from hardware_interface.read_timing import read_request
from models import control_table as ct
from models.errors import IdseError
from models.servo_tables import model_name
from models.units import deg

STARTUP_TIMEOUT_S = 0.05
"""s per status packet during start-up: nothing moves yet, so a slow answer costs nothing (the run's cycles use
the tighter ``HardwareSettings.bus_timeout_s``)."""
STARTUP_RETRIES = 2


def patient(bus, timeout_s: float = STARTUP_TIMEOUT_S, retries: int = STARTUP_RETRIES):
    """The bus client with a longer per-packet timeout and more retries for the duration of the block
    (``DynamixelBus.patience``)."""
    return bus.patience(timeout_s, retries)


def check_servos(bus, layout: ServoLayout) -> None:
    """Every servo of the layout answers a PING with the model its joint's parameters name."""
    for sid in layout.all_ids:
        model = bus.ping(sid)
        joint = layout.joint_of[sid]
        if model is None:
            raise IdseError(f"servo {sid} ({joint}): no answer to PING on the bus")
        want = layout.model_numbers[sid]
        if model != want:
            raise IdseError(f"servo {sid} ({joint}): model number {model} ({model_name(model)}), but the parameters "
                            f"give {want} ({model_name(want)})")


def write_confirmed(bus, sid: int, name: str, value: int, joint: str) -> None:
    """WRITE a register and READ it back; a different value is an IdseError."""
    bus.write(sid, name, int(value))
    back = bus.read(sid, name)
    if back != int(value):
        raise IdseError(f"servo {sid} ({joint}): register {name} reads back {back} after writing {int(value)}")


def configure_registers(bus, layout: ServoLayout, command_mode: str, firmware_registers: np.ndarray | None,
                        torque_limit: int = 1023, torque_mode_now: bool = True, servos=None,
                        current_fraction: float = 0.9) -> dict:
    """The registers of the scheme on each powered servo, each read back; returns what was set as
    ``{joint: {register: value}}``. Torque is not switched off first (these are RAM registers, writable with
    torque on), so an arm already held against gravity is not dropped; unpowered servos get torque off. Each
    powered servo's goal position is first set to its present position, so a servo already on does not jump.
    With ``torque_mode_now`` False a current-mode scheme's servos stay in position mode (for the move to start;
    the bus system switches them over at the plan's start). ``servos`` (``hardware.servos``, a
    ``ServoSettings``) gives the torque limit, moving speed and goal acceleration (None: ``torque_limit``, 0, 0).
    A servo that enters torque mode gets goal torque 0 before the mode, so it never starts on a stale goal.
    Protocol 2.0 servos: ``servo_modes.configure_registers2`` (operating modes switched with torque off)."""
    if layout.protocol == 2:
        from hardware_interface.servo_modes import configure_registers2
        from hardware_interface.settings import ServoSettings

        return configure_registers2(bus, layout, command_mode, firmware_registers, servos or ServoSettings(),
                                    current_fraction, torque_mode_now)
    speed = accel = 0
    if servos is not None:
        torque_limit, speed, accel = servos.torque_limit, servos.moving_speed, servos.goal_acceleration
    if layout.unpowered:
        bus.set_torque(layout.unpowered, False)
    present = bus.bulk_read({sid: ["present_position"] for sid in layout.powered})
    bus.sync_write("goal_position", {sid: int(present[sid]["present_position"]) for sid in layout.powered})
    written: dict[str, dict[str, int]] = {}
    for k, sid in enumerate(layout.powered):
        active = k < len(layout.ids)
        joint = layout.joint_of[sid]
        model = layout.model_numbers[sid]
        regs: dict[str, int] = {}
        torque_mode = active and command_mode == "current"
        if torque_mode and not ct.register("torque_control_mode_enable").on(model):
            raise IdseError(f"servo {sid} ({joint}): {ct.MODEL_NAMES.get(model, model)} has no torque mode, which "
                            "the current-mode scheme needs (MX-64 and MX-106 have it)")
        if torque_mode:
            regs["goal_torque"] = 0  # before the mode: torque mode never starts on a stale goal torque
        if ct.register("torque_control_mode_enable").on(model):
            regs["torque_control_mode_enable"] = 1 if torque_mode and torque_mode_now else 0
        if active and command_mode == "position" and firmware_registers is not None:
            p, i, d = (int(v) for v in np.asarray(firmware_registers)[k])
            regs.update(p_gain=p, i_gain=i, d_gain=d)
        regs["torque_limit"] = int(torque_limit)
        regs["moving_speed"] = int(speed)
        regs["goal_acceleration"] = int(accel)
        for name, value in regs.items():
            write_confirmed(bus, sid, name, value, joint)
        written[joint] = regs
    return written


def return_delays_s(bus, layout: ServoLayout) -> dict[int, float]:
    """s, each powered servo's return delay (``return_delay_time``, 2 us per unit, e-manual): how much later than
    its predecessor's status packet a servo answers in a BULK_READ."""
    with patient(bus):
        return {sid: layout.table(sid).return_delay_s_per_unit * bus.read(sid, "return_delay_time")
                for sid in layout.powered}


def read_measurement(bus, layout: ServoLayout) -> Measurement:
    return measurement_from_raw(layout, bus.bulk_read(read_request(layout)))


def check_start_pose(m: Measurement, layout: ServoLayout, q_start: np.ndarray, tolerance_deg: float) -> None:
    """The measured active joints lie within ``tolerance_deg`` of the plan's start."""
    err = deg(np.abs(m.q - np.asarray(q_start, dtype=float)))
    if np.any(err > tolerance_deg):
        k = int(np.argmax(err))
        raise IdseError(f"{layout.joint_names[k]}: the arm is {err[k]:.1f} deg from the plan's start pose "
                        f"(hardware.start_tolerance_deg is {tolerance_deg}); move it there first")


def torque_on(bus, layout: ServoLayout, m: Measurement) -> None:
    """Goals at the present pose (held joints at their locked angle), then torque on the powered servos."""
    goals = layout.goals_raw(dict(zip(layout.ids, m.q)))
    goals.update(layout.goals_raw(layout.held))
    bus.sync_write("goal_position", goals)
    bus.set_torque(layout.powered, True)


def torque_on_in_place(bus, layout: ServoLayout) -> None:
    """Goals of every powered servo (held ones too) at its present position, then torque on: nothing moves."""
    present = bus.bulk_read({sid: ["present_position"] for sid in layout.powered})
    bus.sync_write("goal_position", {sid: int(present[sid]["present_position"]) for sid in layout.powered})
    bus.set_torque(layout.powered, True)


def start_servos(bus, layout: ServoLayout, command_mode: str, firmware_registers: np.ndarray | None,
                 q_start: np.ndarray, tolerance_deg: float = 5.0, move=None, checks=None) -> tuple[Measurement, dict]:
    """The whole start-up (with ``patient`` timeouts); returns the first measurement and the registers written.

    With ``move`` (a move to start follows, ``hardware_interface.move_to_start``: a callable given the bus that
    raises an IdseError when the move would leave the joint limits) the start pose is not checked but the move
    is, then torque goes on with every powered servo held where it stands, and the servos stay in position mode.
    With ``checks`` (a ``startup_checks.StartupChecks``) the servos' configuration is checked (and written) before
    any other register, and the bus cycle is measured after the registers, before torque goes on."""
    with patient(bus):
        check_servos(bus, layout)
        if checks is not None:
            checks.configuration(bus, layout)
            checks.fast_sync_read(bus, layout)
        written = configure_registers(bus, layout, command_mode, firmware_registers,
                                      torque_mode_now=move is None,
                                      servos=None if checks is None else checks.settings.servos,
                                      current_fraction=0.9 if checks is None else
                                      checks.settings.current_limit_fraction)
        if checks is not None:
            checks.bus_cycle(bus, layout, command_mode)
        m = read_measurement(bus, layout)
        if move is not None:
            move(bus)
            torque_on_in_place(bus, layout)
            return m, written
        if not math.isinf(tolerance_deg):
            check_start_pose(m, layout, q_start, tolerance_deg)
        torque_on(bus, layout, m)
    return m, written
