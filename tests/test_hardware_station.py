"""The hardware station: its ports, the joint-to-servo layout, raw-unit edges, the safety guards' logic, and a
closed loop on the emulator over real ptys."""

import math

import numpy as np
import pytest

from diagrams.hardware_station import make_hardware_station
from diagrams.ports import STATION_INPUTS, STATION_OUTPUTS
from diagrams.scenario import Scenario
from diagrams.sim_station import make_sim_station
from hardware_interface.bus_system import current_command_raw, position_command_raw, servo_layout
from hardware_interface.safety import Guards, HardwareSettings, Watchdog
from models.configurations import active_joint_names, load_parameters
from models.parameters import replace


def _ports(diagram):
    return ({diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())},
            {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())})


def test_hardware_station_ports_equal_the_sim_stations():
    scenario = Scenario()
    params = load_parameters(scenario.config)
    hw = make_hardware_station(scenario, params, active_joint_names(params), "position", bus=None)
    sim = make_sim_station(scenario, params, "position")
    assert _ports(hw.diagram) == _ports(sim.diagram)
    assert _ports(hw.diagram) == (set(STATION_INPUTS), set(STATION_OUTPUTS))


def test_hardware_station_refuses_voltage_mode_schemes_in_one_line():
    from models.errors import IdseError

    scenario = Scenario()
    params = load_parameters(scenario.config)
    with pytest.raises(IdseError, match="voltage mode"):
        make_hardware_station(scenario, params, active_joint_names(params), "voltage", bus=None)


def test_layout_maps_active_joints_and_locked_servos_from_the_parameters():
    params = load_parameters("case_study")
    joints = dict(params.joints)
    joints["joint5"] = replace(joints["joint5"], when_locked="unpowered")  # joint5 pinned, torque off
    joints["joint3"] = replace(joints["joint3"], servo_id=13)
    params = replace(params, joints=joints)
    layout = servo_layout(params, ["joint1", "joint3"])
    assert layout.ids == [1, 13]
    assert layout.held == {2: 0.0, 4: 0.0, 6: 0.0}
    assert layout.unpowered == [5]
    assert layout.powered == [1, 13, 2, 4, 6]
    assert layout.model_numbers[1] == 320 and layout.model_numbers[13] == 310  # MX-106T, MX-64T


def test_position_command_counts_follow_the_encoder_layout():
    # 4096 counts per turn, 2048 at zero (e-manual): +90 deg is 3072, -180 deg is 0, beyond is clipped.
    raw = position_command_raw([0.0, math.pi / 2, -math.pi, 4.0])
    assert list(raw) == [2048, 3072, 0, 4095]


def test_current_command_uses_signed_magnitude_4_5_mA_units():
    # 0.45 A is 100 units; -0.45 A sets bit 10 (1024 + 100); 10 A saturates at 1023.
    assert current_command_raw([0.45, -0.45, 10.0]) == [100, 1124, 1023]


def _guards(**changes):
    settings = replace(HardwareSettings(), **changes)
    return Guards(["a", "b"], np.radians([-90.0, -90.0]), np.radians([90.0, 90.0]), np.array([4.0, 5.0]),
                  settings, bus_period_s=0.01, air_supply_s=120.0)


def test_joint_limit_guard_trips_before_the_limit_from_the_speed_ahead():
    g = _guards(joint_margin_deg=2.0, lookahead_periods=2.0)
    # 87 deg moving at 60 deg/s: 0.02 s ahead it is at 88.2 deg, outside the 88 deg guarded range.
    trip = g.check(1.0, np.radians([87.0, 0.0]), np.radians([60.0, 0.0]), np.zeros(2))
    assert trip is not None and trip.kind == "joint_limit" and "a:" in trip.detail
    # At rest at 87 deg nothing trips; a goal at 88.5 deg does.
    assert g.check(1.0, np.radians([87.0, 0.0]), np.zeros(2), np.zeros(2)) is None
    trip = g.check(1.0, np.zeros(2), np.zeros(2), np.zeros(2), q_goal=np.radians([0.0, -88.5]))
    assert trip.kind == "joint_limit" and "b:" in trip.detail


def test_current_limit_guard_trips_on_a_sustained_current_above_its_share_of_stall():
    g = _guards(current_limit_fraction=0.5, current_limit_periods=3)
    z = np.zeros(2)
    assert g.check(0.0, z, z, np.array([1.99, -2.49])) is None  # limits 2.0 and 2.5 A
    assert g.check(0.0, z, z, np.array([0.0, -2.51])) is None  # one cycle over: a spike
    assert g.check(0.0, z, z, np.array([0.0, 0.0])) is None  # and it is gone: the count restarts
    assert g.check(0.0, z, z, np.array([0.0, -2.51])) is None
    assert g.check(0.0, z, z, np.array([0.0, 2.6])) is None
    trip = g.check(0.0, z, z, np.array([0.0, -2.51]))  # the third cycle in a row
    assert trip.kind == "current_limit" and "b:" in trip.detail


def test_air_supply_guard_stops_the_reserve_before_the_tank_runs_out():
    g = _guards(air_supply_reserve_s=2.0)
    assert g.check(117.99, np.zeros(2), np.zeros(2), np.zeros(2)) is None
    assert g.check(118.0, np.zeros(2), np.zeros(2), np.zeros(2)).kind == "air_supply"


def test_watchdog_trips_after_its_periods_in_a_row_and_resets_on_a_valid_status():
    w = Watchdog(3)
    assert not w.miss() and not w.miss()
    w.valid()
    assert not w.miss() and not w.miss() and w.miss()
    assert w.total_missed == 5


def test_case_study_tracks_its_plan_on_the_emulator_and_writes_a_run_folder(tmp_path):
    from diagrams.run import plan_for
    from diagrams.scenario import load_scenario
    from idse.report.logs import read_csv
    from tests.emulated_arm import CASE_STUDY, GAINS, emulator_for, finish, powered_ids, read_json, start_run

    duration = 3.0
    emu = emulator_for()
    ids = powered_ids(emu)
    try:
        code, out, err = finish(start_run(emu, tmp_path, duration=duration,
                                          overrides=["outputs.plots=true", "outputs.replay=true"]))
        torque_after = [emu.bank.servos[i].get("torque_enable") for i in ids]
        p_registers = {sid: emu.bank.servos[sid].get("p_gain") for sid in (1, 3)}
    finally:
        emu.stop()
    assert code == 0, err
    assert torque_after == [0] * len(ids)  # torque off on normal exit
    names = {p.name for p in tmp_path.iterdir()}
    assert {"summary.json", "log.csv", "log.mat", "timing.csv", "scenario.yaml", "replay.html",
            "fig11_joint1.png", "fig12_joint3.png"} <= names and "faults.json" not in names
    log = read_csv(tmp_path / "log.csv")
    assert np.allclose(np.diff(log.t), 0.01, atol=1e-9) and abs(log.t[-1] - (duration - 0.01)) < 0.015
    # The plan, computed here on its own, against what the emulated servos measured.
    scenario = load_scenario(CASE_STUDY, GAINS)
    from models.configurations import load_parameters

    plan = plan_for(scenario, load_parameters(scenario.config))
    ref = plan.joint_trajectory(hold_s=1.0)
    q_ref = np.array([ref.value(t).ravel() for t in log.t])
    q = np.column_stack([log["q_joint1"], log["q_joint3"]])
    err_deg = np.degrees(np.sqrt(np.mean((q - q_ref) ** 2, axis=0)))
    travel_deg = np.degrees(np.ptp(q_ref, axis=0))
    assert travel_deg[1] > 5.0  # joint3 really moves in these seconds
    assert np.all(err_deg < 0.1 * travel_deg.max()), (err_deg, travel_deg)
    # Firmware PID registers written at start-up: P = 8 Kp_fw, Kp_fw the SI gain in PWM per count
    # (12 V over 1023 PWM steps, 4096 counts per turn).
    kp_si = {1: 72.55, 3: 56.91}
    for sid, kp in kp_si.items():
        p_expected = 8.0 * kp / ((4096 / (2 * math.pi)) * (12.0 / 1023.0))
        assert abs(p_registers[sid] - p_expected) <= 1.0, (sid, p_registers[sid], p_expected)
    summary = read_json(tmp_path / "summary.json")
    assert summary["mode"] == "hardware" and summary["status"] == "done"
    timing = read_csv(tmp_path / "timing.csv")
    in_run = timing.t >= 0  # the move to start's cycles come first, at negative times
    assert summary["bus"]["cycles"] == int(np.sum(in_run)) == round(duration / 0.01)
    assert summary["bus"]["move_to_start_cycles"] == int(np.sum(~in_run)) and np.all(np.diff(timing.t) > 0)


def test_a_port_that_cannot_be_opened_is_a_one_line_error_with_nothing_written(tmp_path):
    from tests.conftest import assert_one_line_error, run_idse

    out = tmp_path / "run"
    proc = run_idse("hardware", "run", "scenarios/case_study.yaml", "--port", str(tmp_path / "no-such-tty"),
                    "--out", str(out), timeout=120)
    assert proc.returncode == 2
    assert_one_line_error(proc, "no-such-tty")
    assert not out.exists() or not any(out.iterdir())


def test_rows_are_on_disk_as_soon_as_they_are_appended(tmp_path):
    from hardware_interface.timing import CsvRows

    rows = CsvRows(tmp_path / "rows.csv", ("t", "x"))
    rows.append((0.0, 1.5))
    rows.append((0.01, float("nan")))
    assert (tmp_path / "rows.csv").read_text().splitlines() == ["t,x", "0,1.5", "0.01,nan"]  # before close
    rows.close()


def _blocks(request, layout):
    from hardware_interface.read_timing import read_blocks

    return {sid: (address, length) for sid, address, length in
            read_blocks(request, {sid: layout.table(sid) for sid in request})}


def test_a_current_mode_loop_reads_every_torque_mode_first_then_one_servo_a_cycle_without_the_current_register():
    from hardware_interface.read_timing import longest_request, loop_read_requests

    params = load_parameters("spatial6")
    layout = servo_layout(params, active_joint_names(params))
    requests = loop_read_requests(layout, False, "current")
    # e-manual (MX-64/106 T): present position at 36, present temperature at 43, torque control mode enable at 70.
    status, with_mode = (36, 43 - 36 + 1), (36, 70 - 36 + 1)
    assert _blocks(requests[0], layout) == {sid: with_mode for sid in layout.ids}
    turns = [_blocks(r, layout) for r in requests[1:]]
    assert len(turns) == len(layout.ids) == 6
    for sid, blocks in zip(layout.ids, turns):  # one servo's mode a cycle, each servo once a turn
        assert blocks == {s: with_mode if s == sid else status for s in layout.ids}
    assert _blocks(longest_request(requests, layout), layout) in turns
    # With the current register (68-69) the mode (70) costs one byte: every servo, every cycle.
    with_current = loop_read_requests(layout, True, "current")
    assert len(with_current) == 1 and _blocks(with_current[0], layout) == {sid: with_mode for sid in layout.ids}
    # Position mode reads no mode register.
    position = loop_read_requests(layout, False, "position")
    assert len(position) == 1 and _blocks(position[0], layout) == {sid: status for sid in layout.ids}
