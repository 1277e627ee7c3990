"""The MX (Protocol 1.0) control table and its raw units, against the ROBOTIS e-manual's tables typed by hand."""

import math

import pytest

import models.control_table as ct

# (name, address, size, access) from the e-manual's MX-64T (Protocol 1.0) control table.
E_MANUAL = [
    ("model_number", 0, 2, "R"), ("firmware_version", 2, 1, "R"), ("id", 3, 1, "RW"), ("baud_rate", 4, 1, "RW"),
    ("return_delay_time", 5, 1, "RW"), ("cw_angle_limit", 6, 2, "RW"), ("ccw_angle_limit", 8, 2, "RW"),
    ("temperature_limit", 11, 1, "RW"), ("min_voltage_limit", 12, 1, "RW"), ("max_voltage_limit", 13, 1, "RW"),
    ("max_torque", 14, 2, "RW"), ("status_return_level", 16, 1, "RW"), ("alarm_led", 17, 1, "RW"),
    ("shutdown", 18, 1, "RW"), ("multi_turn_offset", 20, 2, "RW"), ("resolution_divider", 22, 1, "RW"),
    ("torque_enable", 24, 1, "RW"), ("led", 25, 1, "RW"), ("d_gain", 26, 1, "RW"), ("i_gain", 27, 1, "RW"),
    ("p_gain", 28, 1, "RW"), ("goal_position", 30, 2, "RW"), ("moving_speed", 32, 2, "RW"),
    ("torque_limit", 34, 2, "RW"), ("present_position", 36, 2, "R"), ("present_speed", 38, 2, "R"),
    ("present_load", 40, 2, "R"), ("present_voltage", 42, 1, "R"), ("present_temperature", 43, 1, "R"),
    ("registered", 44, 1, "R"), ("moving", 46, 1, "R"), ("lock", 47, 1, "RW"), ("punch", 48, 2, "RW"),
    ("current", 68, 2, "RW"), ("torque_control_mode_enable", 70, 1, "RW"), ("goal_torque", 71, 2, "RW"),
    ("goal_acceleration", 73, 1, "RW"),
]


def test_every_register_has_the_e_manual_address_size_and_access():
    assert [(r.name, r.address, r.size, r.access) for r in ct.REGISTERS.values()] == E_MANUAL


def test_registers_do_not_overlap_and_fit_the_74_byte_table():
    spans = sorted((r.address, r.address + r.size) for r in ct.REGISTERS.values())
    assert all(a_end <= b_start for (_, a_end), (b_start, _) in zip(spans, spans[1:]))
    assert spans[-1][1] == ct.TABLE_SIZE == 74


def test_torque_mode_registers_exist_on_mx64_and_mx106_only():
    names = {m: {r.name for r in ct.registers_of(m)} for m in (29, 310, 320)}
    for reg in ("current", "torque_control_mode_enable", "goal_torque"):
        assert reg not in names[29] and reg in names[310] and reg in names[320]
    assert ct.MODEL_NAMES == {29: "MX-28", 310: "MX-64", 320: "MX-106"}


def test_error_bits_are_numbered_as_in_the_status_packet():
    assert ct.error_names(0x20) == ["overload"]
    assert ct.error_names(0x01 | 0x40) == ["input_voltage", "instruction"]
    assert ct.error_byte(["range", "checksum"]) == 0x08 | 0x10


def test_signed_magnitude_registers_put_the_direction_in_bit_10():
    assert ct.speed_to_rad_s(1024 + 100) == pytest.approx(-100 * 0.114 * 2 * math.pi / 60)
    assert ct.rad_s_to_speed(-100 * 0.114 * 2 * math.pi / 60) == 1124
    assert ct.goal_torque_to_amps(1024 + 200) == pytest.approx(-0.9)
    assert ct.amps_to_goal_torque(0.9) == 200
    assert ct.load_to_fraction(1023) == 1.0


def test_current_baud_and_position_units_follow_the_e_manual():
    assert ct.current_to_amps(2048) == 0.0 and ct.current_to_amps(2048 + 1000) == pytest.approx(4.5)
    assert ct.baud_from_register(1) == 1_000_000 and ct.baud_from_register(34) == pytest.approx(57142.857, rel=1e-6)
    assert ct.register_from_baud(1_000_000) == 1 and ct.register_from_baud(57600) == 34
    assert ct.rad_to_counts(math.pi) == pytest.approx(4096) and ct.counts_to_rad(0) == pytest.approx(-math.pi)
