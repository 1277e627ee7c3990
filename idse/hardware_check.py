"""``idse hardware check``: everything a hardware run checks before torque goes on, as a go/no-go list, without
ever enabling torque or changing a register.

Items, in the order a run meets them: the plan and its preview (with the current budget), the scheme on these
servos, the USB adapter's latency timer (read, not changed), every servo answering with the model its joint's
parameters name (and, when none answers, at which baud rate they do), each servo's configuration
(``hardware_interface.servo_config``: what ``--configure`` would write), the measured bus cycle against the
period (its SYNC_WRITE rewrites each goal position with the value it holds, so nothing moves), the arm's present
pose against the joint limits and the move to start's current budget, the IMU frame rate (``--imu-port``) and the
camera's frame rate (``--camera``). The only writes are those no-op goal positions.
"""

import time
from dataclasses import dataclass, field

from models.errors import IdseError
from models.units import deg

PROBE_BAUDS = (1_000_000, 57_600, 115_200, 2_000_000, 3_000_000, 500_000, 2_250_000, 2_500_000, 400_000, 250_000,
               200_000, 19_200, 9_600)
"""Baud rates tried, fastest first after the usual two, when no servo answers at the scenario's (e-manual table)."""
RATE_WINDOW_S = 1.0
"""s over which the IMU and camera frame rates are counted."""
RATE_FRACTION = 0.9
"""Share of the nominal rate a sensor must deliver to be a go."""


@dataclass
class Item:
    """One line of the list."""

    name: str
    go: bool
    detail: str

    def line(self) -> str:
        return f"{'go   ' if self.go else 'NO-GO'}  {self.name}: {self.detail}"


@dataclass
class CheckReport:
    items: list[Item] = field(default_factory=list)

    @property
    def go(self) -> bool:
        return all(i.go for i in self.items)

    def add(self, name: str, go: bool, detail: str) -> None:
        self.items.append(Item(name, go, detail))

    def text(self) -> str:
        problems = sum(not i.go for i in self.items)
        tail = "go" if self.go else f"no-go: {problems} problem{'s' if problems != 1 else ''}"
        return "\n".join([i.line() for i in self.items] + [tail])

    def as_dict(self) -> dict:
        return {"go": self.go, "items": [{"name": i.name, "go": i.go, "detail": i.detail} for i in self.items]}


def _plan(scenario, params, report: CheckReport):
    """The plan and its preview, or None (a no-go line says why)."""
    from diagrams.hardware_station import check_command_mode
    from diagrams.run import plan_for
    from systems.controllers import CONTROLLER_SCHEMES

    try:
        plan = plan_for(scenario, params)
    except IdseError as e:
        report.add("plan", False, str(e))
        return None
    budget = plan.preview.summary.get("current_budget", {})
    worst = min(budget.get("joints", {}).items(), key=lambda kv: kv[1]["margin"], default=None)
    detail = f"{len(plan.joint_names)} active joints, {plan.duration:.1f} s, feasibility preview passed"
    if worst is not None:
        detail += (f"; peak current {worst[1]['peak_a']:.2f} A on {worst[0]} against its {worst[1]['guard_a']:.2f} A "
                   f"guard ({worst[1]['margin']:.0%} left)")
    report.add("plan", True, detail)
    scheme = scenario.controller.scheme
    mode = getattr(CONTROLLER_SCHEMES.get(scheme), "command_mode", None)
    if isinstance(mode, str):
        try:
            check_command_mode(mode, scheme)
        except IdseError as e:
            report.add("scheme", False, str(e))
    return plan


def _servos(bus, layout, report: CheckReport, baud: int) -> list[int]:
    """PING every servo of the layout; the IDs that answered with the right model."""
    from models.servo_tables import model_name

    good, answered = [], []
    for sid in layout.all_ids:
        joint, want = layout.joint_of[sid], layout.model_numbers[sid]
        model = bus.ping(sid)
        if model is None:
            report.add(f"servo {sid}", False, f"{joint}: no answer to PING at {baud} bps")
            continue
        answered.append(sid)
        if model != want:
            report.add(f"servo {sid}", False, f"{joint}: model number {model} ({model_name(model)}), but the "
                                              f"parameters give {want} ({model_name(want)})")
            continue
        alarms = bus.alarms.get(sid) or []
        if alarms:
            report.add(f"servo {sid}", False, f"{joint}: its status reports {', '.join(alarms)}")
            continue
        report.add(f"servo {sid}", True, f"{joint}: {model_name(model)}")
        good.append(sid)
    if not answered:
        found = _probe_bauds(bus, layout.all_ids, baud)
        if found:
            rate, ids = found
            table = layout.table(ids[0])
            code = table.baud_code(rate)
            address = table.register("baud_rate").address
            report.add("baud rate", False, f"no servo answers at {baud} bps, servo(s) {', '.join(map(str, ids))} "
                                           f"answer at {rate:.0f} bps (baud register {code}); set their baud rate "
                                           f"register ({address}) to {table.baud_code(baud)} for {baud} bps, or run "
                                           f"at {rate:.0f} bps (--baud)")
    return good


def _probe_bauds(bus, ids, baud: int):
    """(baud rate, IDs) of the first other standard rate at which some of ``ids`` answer, else None; the port is
    set back to ``baud``."""
    try:
        for rate in PROBE_BAUDS:
            if rate == baud or bus.port.getCFlagBaud(rate) <= 0:
                continue
            bus.port.setBaudRate(rate)
            bus.baud = rate
            ids_found = [sid for sid in ids if bus.ping(sid) is not None]
            if ids_found:
                return rate, ids_found
        return None
    finally:
        bus.port.setBaudRate(baud)
        bus.baud = baud


def _configuration(bus, params, settings, ids, report: CheckReport) -> None:
    from hardware_interface.servo_config import config_table, configured_eeprom, mismatches_of, read_table, servo_ids

    want = configured_eeprom(params, settings.servos)
    joint_of = {sid: name for name, sid in servo_ids(params).items()}
    clean = []
    for sid in ids:
        problems = mismatches_of(sid, joint_of[sid], read_table(bus, sid, config_table(want[sid])), want[sid])
        for m in problems:
            report.add(f"config {sid}", False, m.text)
        if not problems:
            clean.append(sid)
    if clean:
        if config_table(next(iter(want.values()))).protocol == 2:
            detail = ("position limits from the joint limits, status return level 2, drive mode 0, homing offset 0, "
                      "shutdown on overheating, electrical shock and overload, return delay and PWM limit as "
                      "hardware.servos says")
        else:
            detail = ("joint mode, angle limits from the joint limits, status return level 2, return delay and max "
                      "torque as hardware.servos says")
        report.add("configuration", True, f"servo(s) {', '.join(map(str, clean))}: {detail}")


def _cycle(bus, layout, settings, period_s: float, command_mode, report: CheckReport) -> None:
    from hardware_interface.bus_cycle import measure_cycle, present_goals
    from hardware_interface.read_timing import longest_request, loop_read_requests

    request = longest_request(loop_read_requests(layout, settings.read_current, command_mode), layout)
    if bus.protocol == 2 and settings.fast_sync_read:
        bus.use_fast_sync_read(layout.powered)
    delays = sum(bus.read(sid, "return_delay_time") * layout.table(sid).return_delay_s_per_unit for sid in request)
    m = measure_cycle(bus, list(layout.powered), request, delays, period_s=period_s, budget=settings.cycle_budget,
                      goals=present_goals(bus, layout.powered))
    report.add("bus cycle", m.fits, (m.problem() or m.line()).split(": ", 1)[1])


def _pose_and_move(bus, run_like, report: CheckReport) -> None:
    from hardware_interface.move_to_start import check_move
    from idse.hardware_run import move_budget_or_refuse

    settings = run_like.scenario.hardware
    try:
        q0 = check_move(bus, run_like.params, run_like.layout, run_like.plan.q[0])
    except IdseError as e:
        report.add("start pose", False, str(e))
        return
    if settings.move_to_start_speed_deg_s <= 0:
        err = max((abs(a - b) for a, b in zip(q0, run_like.plan.q[0])), default=0.0)
        ok = deg(err) <= settings.start_tolerance_deg
        report.add("start pose", ok, f"the arm is {deg(err):.1f} deg from the plan's start (no move to start; "
                                     f"hardware.start_tolerance_deg is {settings.start_tolerance_deg})")
        return
    try:
        budget = move_budget_or_refuse(run_like, q0)
        report.add("move to start", True, budget.line().split(": ", 1)[1])
    except IdseError as e:
        report.add("move to start", False, str(e))


def _imu(imu_port: str, scenario, report: CheckReport) -> None:
    from hardware_interface.errors import PortGone
    from hardware_interface.imu_link import ImuLink
    from hardware_interface.imu_system import IMU_MOUNTS

    rate = scenario.instrumentation.imu.rate_hz
    try:
        with ImuLink(imu_port, timeout_s=0.0) as link:
            counts = dict.fromkeys(IMU_MOUNTS, 0)
            end = time.monotonic() + RATE_WINDOW_S
            while time.monotonic() < end:
                for frame in link.poll():
                    if frame.imu_id in counts:
                        counts[frame.imu_id] += 1
                time.sleep(0.005)
            stats = link.parser
    except PortGone as e:
        report.add("imu", False, str(e))
        return
    for imu_id, mount in IMU_MOUNTS.items():
        got = counts[imu_id] / RATE_WINDOW_S
        report.add(f"imu {imu_id}", got >= RATE_FRACTION * rate,
                   f"{mount}: {got:.0f} frames/s over {RATE_WINDOW_S:g} s (instrumentation.imu.rate_hz {rate:g}; "
                   f"{stats.corrupted} corrupted, {stats.dropped} dropped on the link)")


def _camera(scenario, camera, calibration, report: CheckReport) -> None:
    from idse.hardware_run import camera_for

    try:
        tracker = camera_for(scenario, camera, calibration)
    except IdseError as e:
        report.add("camera", False, str(e))
        return
    if tracker is None:
        return
    rate = scenario.instrumentation.camera.rate_hz
    tracker.start()
    try:
        time.sleep(RATE_WINDOW_S)
        frames, estimate, error = tracker.frames, tracker.latest(), tracker.error
    finally:
        tracker.close()
    got = frames / RATE_WINDOW_S
    ok = error is None and got >= RATE_FRACTION * rate and estimate is not None
    detail = (f"{got:.0f} frames/s over {RATE_WINDOW_S:g} s (instrumentation.camera.rate_hz {rate:g}), base marks "
              f"{'seen' if estimate is not None else 'not seen'}" + (f"; failed: {error}" if error else ""))
    report.add("camera", ok, detail)


@dataclass
class _RunLike:
    scenario: object
    params: object
    plan: object
    layout: object


def check_hardware(scenario, port: str, baud: int, imu_port: str | None = None, camera: str | None = None,
                   calibration: str | None = None) -> CheckReport:
    """The go/no-go list of a run of ``scenario`` on ``port``; see the module docstring. A port that cannot be
    opened is a one-line IdseError (exit 2), like a bad scenario."""
    from hardware_interface.bus_system import bus_protocol, servo_layout
    from hardware_interface.dynamixel_bus import DynamixelBus
    from hardware_interface.usb_latency import check_usb_latency
    from models.configurations import load_parameters
    from models.parameters import require_servos
    from systems.controllers import CONTROLLER_SCHEMES

    settings = scenario.hardware
    params = load_parameters(scenario.config, scenario.params_file or None)
    require_servos(params)  # a joint without a servo: a user error, before any port opens
    report = CheckReport()
    plan = _plan(scenario, params, report)
    joint_names = list(plan.joint_names) if plan is not None else None
    usb = check_usb_latency(port, settings.sysfs_root, settings.usb_latency_ms, set_it=False)
    report.add("usb latency", usb.problem is None and (usb.ms is None or usb.ms <= settings.usb_latency_ms),
               usb.problem or usb.line().split(": ", 1)[1])
    with DynamixelBus(port, baud, timeout_s=settings.bus_timeout_s, retries=settings.retries,
                      protocol=bus_protocol(params)) as bus:
        with bus.patience(0.05, 2):
            if joint_names is None:
                from models.configurations import active_joint_names

                joint_names = active_joint_names(params)
            layout = servo_layout(params, joint_names)
            good = _servos(bus, layout, report, baud)
            _configuration(bus, params, settings, good, report)
            if set(good) == set(layout.all_ids):
                scheme = CONTROLLER_SCHEMES.get(scenario.controller.scheme)
                _cycle(bus, layout, settings, scenario.instrumentation.bus.period_s,
                       getattr(scheme, "command_mode", None), report)
                if plan is not None:
                    _pose_and_move(bus, _RunLike(scenario, params, plan, layout), report)
            else:
                report.add("bus cycle", False, "not measured: not every servo answered with its model")
    if imu_port:
        _imu(imu_port, scenario, report)
    _camera(scenario, camera, calibration, report)
    return report
