"""``Emulator``: virtual hardware of the free-base arm behind the serial protocol, on real pseudo-terminals.

``Emulator(scenario, params, faults=[], realtime=True).start()`` returns ``EmulatorPorts(bus, imu, tcp)``:
the bus pty (Dynamixel Protocol 1.0, the servos of ``models.parameters.servo_ids(params)``), the IMU pty (the
relay's frame stream, ``hardware_interface.imu_link``) and, with ``tcp_port``, a ``socket://127.0.0.1:PORT``
URL of the same bus. ``params`` is the arm being emulated: it may differ from the controller's (a ``--params``
file with mass, friction or motor-constant errors), so simulation and "hardware" disagree as on the real table.

With ``realtime`` a thread steps the simulation to the wall clock (emulated time = seconds since ``start``);
without it time stands still until the caller calls ``advance(dt)`` (deterministic tests). ``stop()`` ends
the threads and closes the ports.

Timing is the factory's unless asked otherwise: every servo's return delay 250 (500 us, e-manual) and an FTDI
USB adapter with its latency timer at 16 ms (``emulator.usb_adapter``), which ``EmulatorPorts.sysfs_root``
exposes as ``sys/bus/usb-serial/devices/ttyUSB0/latency_timer`` for the device ``EmulatorPorts.usb``, a link to
the bus pty: a client that writes 1 there gets the 1 ms adapter. ``FAST`` (return delay 0, an ideal adapter) is
for tests whose claim is not about timing. ``configured`` programs each servo's EEPROM as ``idse hardware run
--configure`` leaves it for this scenario (``hardware_interface.servo_config``): an arm set up before.
"""

import random
import sys
import threading
import time
from dataclasses import dataclass

from emulator.faults import Fault, parse_faults
from emulator.physics import ArmPhysics, FirmwareSettings, FirmwareSettings2, locked_present
from emulator.serial_server import BusServer, Pty
from emulator.servo_bank import EmulatedServo, ServoBank, initial_table
from emulator.servo_bank2 import ServoBank2
from emulator.usb_adapter import FACTORY_LATENCY_MS, FtdiChip, UsbSysfs
from hardware_interface import realtime
from hardware_interface.imu_link import encode_frame
from hardware_interface.imu_system import IMU_MOUNTS
from models.configurations import active_joint_names
from models.parameters import ArmParameters, require_servos, servo_catalog, servo_ids
from models.servo_tables import table_for

IMU_IDS = {mount: imu_id for imu_id, mount in IMU_MOUNTS.items()}
"""IMU id in the frames by mount (``hardware_interface.imu_system.IMU_MOUNTS``): 1 on the base, 2 at the end
effector."""
STEP_S = 0.002
"""Wall-clock period of the simulation thread's loop."""
SWITCH_INTERVAL_S = 0.0002
"""Python thread switch interval while an emulator runs in the process (``sys.setswitchinterval``)."""
_RUNNING: set[int] = set()
_RUNNING_LOCK = threading.Lock()
_SAVED_SWITCH_INTERVAL = [0.005]


FACTORY_RETURN_DELAY = 250
"""Return delay register at the factory: 250 x 2 us = 500 us (e-manual, all MX models)."""
FAST = {"usb_latency_ms": None, "return_delay": 0}
"""Keyword arguments of an emulator without the factory's waits: no return delay, an ideal USB adapter."""


@dataclass
class EmulatorPorts:
    """Where the emulated hardware listens."""

    bus: str
    imu: str
    tcp: str | None = None
    usb: str | None = None
    """The bus as a USB-serial device (``.../dev/ttyUSB0``, a link to ``bus``), with the adapter model only."""
    sysfs_root: str | None = None
    """The sysfs tree holding that device's ``latency_timer`` (``hardware.sysfs_root`` of a run)."""


@dataclass
class FaultState:
    drop: float = 0.0
    corrupt: float = 0.0
    imu_loss: float = 0.0


class Emulator:
    """See the module docstring. ``return_delay`` (register units, 2 us) sets every servo's return delay."""

    def __init__(self, scenario, params: ArmParameters, faults=(), realtime: bool = True,
                 tcp_port: int | None = None, return_delay: int = FACTORY_RETURN_DELAY,
                 usb_latency_ms: int | None = FACTORY_LATENCY_MS, configured: bool = False) -> None:
        self.scenario, self.params, self.realtime = scenario, params, realtime
        self.tcp_port = tcp_port
        if usb_latency_ms is not None and not 1 <= usb_latency_ms <= 255:
            raise ValueError(f"usb_latency_ms: an FTDI latency timer lies in 1..255 ms, got {usb_latency_ms}")
        self.usb_latency_ms = usb_latency_ms
        self.usb: UsbSysfs | None = None
        self.faults = parse_faults(faults)
        self.fault_state = FaultState()
        self.timed: list[Fault] = []
        for f in self.faults:
            if f.kind in ("drop", "corrupt"):
                setattr(self.fault_state, f.kind, f.probability)
            elif f.kind == "imu-loss":
                self.fault_state.imu_loss = f.probability
            else:
                self.timed.append(f)
        self.rng = random.Random(scenario.seed)
        require_servos(params, "the emulator")  # it serves a servo for every joint
        active = set(active_joint_names(params))
        catalog = servo_catalog()
        self.protocol = catalog[next(iter(params.joints.values())).servo].protocol
        """The protocol the bus speaks: that of the servos the parameters name (one per arm)."""
        servos: dict[int, EmulatedServo] = {}
        settings: dict[str, FirmwareSettings | FirmwareSettings2] = {}
        locked_values = {}
        for joint, servo_id in servo_ids(params).items():
            jp = params.joints[joint]
            model = catalog[jp.servo].model_number
            baud_reg = table_for(model).baud_code(scenario.instrumentation.bus.baud_rate)
            servo = EmulatedServo(joint, model, initial_table(model, servo_id, baud_reg, return_delay),
                                  locked=joint not in active)
            if servo.locked:
                locked_values[joint] = locked_present(params, joint)
                servo.set("torque_enable", 1 if jp.when_locked == "hold" else 0)
                servo.set("goal_position", locked_values[joint]["present_position_raw"])
            elif self.protocol == 2:
                settings[joint] = FirmwareSettings2(p_gain=servo.get("position_p_gain"),
                                                    i_gain=servo.get("position_i_gain"),
                                                    d_gain=servo.get("position_d_gain"),
                                                    goal_pwm=servo.get("goal_pwm"))
            else:
                settings[joint] = FirmwareSettings(p_gain=servo.get("p_gain"), i_gain=servo.get("i_gain"),
                                                   d_gain=servo.get("d_gain"), torque_limit=servo.get("torque_limit"))
            servos[servo_id] = servo
        if configured:
            from hardware_interface.servo_config import configured_eeprom

            for servo_id, values in configured_eeprom(params, scenario.hardware.servos).items():
                for name, value in values.items():
                    servos[servo_id].set(name, value)
                if self.protocol == 1:
                    servos[servo_id].set("torque_limit", servos[servo_id].get("max_torque"))
        for f in self.timed:
            if f.kind in ("silent", "reboot", "error") and f.servo_id not in servos:
                raise_unknown(f, servos)
            if f.kind == "error" and f.bit not in _error_bits(self.protocol):
                from models.errors import IdseError

                raise IdseError(f"--fault error:{f.servo_id}:{f.bit}: not an error bit of Protocol {self.protocol}.0 "
                                f"servos (known: {', '.join(_error_bits(self.protocol))})")
        self.physics = ArmPhysics(scenario, params, settings)
        for servo in servos.values():
            if not servo.locked:
                k = self.physics.joints.index(servo.joint)
                servo.set("goal_position", int(self.physics.goal_counts[k]))
        self.bank = (ServoBank2 if self.protocol == 2 else ServoBank)(servos, self.physics, locked_values)
        self.bank.refresh(t=0.0)
        self.imu_seq = dict.fromkeys(IMU_IDS, 0)
        self.imu_frames_sent = 0
        self._next_imu = self.physics.imu_period
        self._stop = threading.Event()
        self._step_lock = threading.Lock()
        self._frozen = False
        """Whether this emulator holds a freeze of the heap (``hardware_interface.realtime``), from start to stop."""
        self._t0: float | None = None
        """perf_counter() at emulated time 0 (realtime only)."""
        self._thread = None
        self.bus_server = None
        self.imu_pty = None
        self.ports = None
        self.closed_by_fault = False
        self.max_lag_s = 0.0
        """Longest time one step of the simulation thread took to catch up with the wall clock (s)."""

    # --- life cycle -----------------------------------------------------------------------------------------

    def start(self) -> EmulatorPorts:
        # Replies are timed to tens of microseconds: the bus thread must get the interpreter soon after a request
        # arrives, not after the default 5 ms switch interval of the simulation (or a caller's) thread.
        with _RUNNING_LOCK:
            if not _RUNNING:
                _SAVED_SWITCH_INTERVAL[0] = sys.getswitchinterval()
                sys.setswitchinterval(min(_SAVED_SWITCH_INTERVAL[0], SWITCH_INTERVAL_S))
            _RUNNING.add(id(self))
        if not self._frozen:  # its replies are timed: no full collector pass while it runs (realtime)
            realtime.freeze()
            self._frozen = True
        self.bus_server = BusServer(self.bank, self.fault_state, self.rng, self.tcp_port, self.protocol)
        if self.realtime:
            self.bus_server.before_packet = self._catch_up
        self.imu_pty = Pty()
        if self.usb_latency_ms is not None:
            self.usb = UsbSysfs(self.bus_server.pty.path, self.usb_latency_ms)
            now = time.perf_counter()
            self.bus_server.chips = {side: FtdiChip(self.usb_latency_ms, self.usb.latency_file, now)
                                     for side in ("pty", "tcp")}
        self.bus_server.start()
        self.ports = EmulatorPorts(self.bus_server.pty.path, self.imu_pty.path, self.bus_server.tcp_url,
                                   self.usb.device if self.usb else None, self.usb.sysfs_root if self.usb else None)
        if self.realtime:
            self._thread = threading.Thread(target=self._run, name="emulator-sim", daemon=True)
            self._thread.start()
        return self.ports

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self.bus_server is not None:
            self.bus_server.stop()
        if self.imu_pty is not None:
            self.imu_pty.close()
        if self.usb is not None:
            self.usb.remove()
        with _RUNNING_LOCK:
            if id(self) in _RUNNING:
                _RUNNING.discard(id(self))
                if not _RUNNING:  # the last emulator of the process restores the interpreter's setting
                    sys.setswitchinterval(_SAVED_SWITCH_INTERVAL[0])
        if self._frozen:
            self._frozen = False
            realtime.thaw()

    def __enter__(self) -> "Emulator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def time(self) -> float:
        """Emulated seconds since start."""
        return self.physics.time

    @property
    def clock_origin(self) -> float | None:
        """``time.monotonic()`` (= ``perf_counter`` on Linux) at emulated time 0 while ``realtime`` runs, else None:
        emulated time t happened at ``clock_origin + t`` (the camera stamps its frames with it)."""
        return self._t0

    def advance(self, dt: float) -> None:
        """Step the emulated time by ``dt`` seconds (when not ``realtime``)."""
        self._advance_to(self.physics.time + dt)

    # --- the simulation thread ------------------------------------------------------------------------------

    def _run(self) -> None:
        self._t0 = t0 = time.perf_counter() - self.physics.time
        while not self._stop.is_set():
            with self._step_lock:
                target = time.perf_counter() - t0
                self._advance_to(target)
                self.max_lag_s = max(self.max_lag_s, time.perf_counter() - t0 - target)
            time.sleep(STEP_S)

    def _catch_up(self) -> None:
        """Before the servos act on a packet (bus thread): step the emulated time to the present, so a read returns
        the state of now and a goal takes effect when it arrives, not at the simulation thread's next step (up to
        ``STEP_S`` later): the emulated hardware keeps one time base with its client. The plant is discrete, so the
        step taken is the one nearest the present (its state stands for the instants within half a step of it),
        rather than the last one before it, which would make every read and every goal half a step late."""
        if self._t0 is not None and not self._stop.is_set():
            h = self.scenario.plant_time_step_s
            with self._step_lock:
                now = time.perf_counter() - self._t0
                self._advance_to(round(now / h) * h if h > 0 else now)

    def _advance_to(self, t: float) -> None:
        """Step to ``t``: IMU frames at their instants, the firmware's overload check at each IMU tick."""
        while self._next_imu <= t and not self._stop.is_set():
            self.physics.advance_to(self._next_imu)
            self._emit_imu(self._next_imu)
            self.bank.refresh(t=self._next_imu)
            self._timed_faults(self._next_imu)
            self._next_imu += self.physics.imu_period
        self.physics.advance_to(t)
        self._timed_faults(self.physics.time)

    def _emit_imu(self, t: float) -> None:
        if self.imu_pty is None:
            return
        out = b""
        raw = self.physics.imu_raw
        for mount, imu_id in IMU_IDS.items():
            gyro, accel = raw[mount]
            seq = self.imu_seq[mount]
            self.imu_seq[mount] = (seq + 1) & 0xFFFF
            if self.fault_state.imu_loss and self.rng.random() < self.fault_state.imu_loss:
                continue
            out += encode_frame(imu_id, seq, int(round(t * 1e6)), gyro, accel)
            self.imu_frames_sent += 1
        if out:
            self.imu_pty.write(out)

    def _timed_faults(self, now: float) -> None:
        due = [f for f in self.timed if f.at_s <= now]
        if not due:
            return
        self.timed = [f for f in self.timed if f.at_s > now]
        for f in due:
            if f.kind == "silent":
                self.bank.servos[f.servo_id].silent = True
            elif f.kind == "reboot":
                self.bank.reboot(self.bank.servos[f.servo_id])
            elif f.kind == "error":
                self.bank.raise_alarm(self.bank.servos[f.servo_id], f.bit)
            elif f.kind == "close" and self.bus_server is not None:
                self.closed_by_fault = True
                self.bus_server.close_ports()


def _error_bits(protocol: int) -> tuple[str, ...]:
    from models.control_table import ERROR_BITS
    from models.control_table2 import HARDWARE_ERROR_BITS

    return tuple(HARDWARE_ERROR_BITS.values()) if protocol == 2 else ERROR_BITS


def raise_unknown(fault: Fault, servos: dict) -> None:
    from models.errors import IdseError

    raise IdseError(f"--fault {fault.kind}: no servo with ID {fault.servo_id} on the bus (IDs: "
                    f"{', '.join(str(i) for i in sorted(servos))})")
