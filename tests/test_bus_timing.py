"""The bus cycle's read timeout and the IMU watchdog's default, against the byte layout and the settings."""

import pytest

from hardware_interface.bus_system import ServoBusSystem, servo_layout
from hardware_interface.safety import HardwareSettings
from models.configurations import load_parameters


def _bus_system(settings, period_s=0.01, return_delay_s=0.0):
    params = load_parameters("case_study")
    return ServoBusSystem(None, servo_layout(params, ["joint1", "joint3"]), "position", period_s, settings, 120.0,
                          return_delay_s=return_delay_s)


def test_read_margin_is_the_budget_share_less_the_status_wire_time_at_least_the_floor():
    # Case study: joints 1 and 3 active (status block 36..69, 34 bytes, + 6 bytes of packet), joints 2, 4, 5, 6
    # held (block 36..43, 8 bytes, + 6): 2 * 40 + 4 * 14 = 136 bytes, 10 bits each at 1 Mbps = 1.36 ms.
    wire = 136 * 10 / 1e6
    settings = HardwareSettings()  # budget 0.9, retries 1, floor 2 ms
    system = _bus_system(settings)
    assert system.read_margin_s(0.0) == pytest.approx(0.9 * 0.01 / 2 - wire)
    assert system.read_margin_s(0.001) == pytest.approx((0.9 * 0.01 - 0.001) / 2 - wire)
    # A short period leaves less than the floor: the floor, with the servos' return delays added.
    assert _bus_system(settings, period_s=0.005, return_delay_s=0.003).read_margin_s(0.0) == pytest.approx(0.005)


def test_imu_watchdog_defaults_to_three_frame_periods_unless_seconds_are_given():
    assert HardwareSettings().imu_timeout(100.0) == pytest.approx(0.03)
    assert HardwareSettings(imu_timeout_periods=12).imu_timeout(50.0) == pytest.approx(0.24)
    assert HardwareSettings(imu_timeout_s=0.1).imu_timeout(100.0) == pytest.approx(0.1)
