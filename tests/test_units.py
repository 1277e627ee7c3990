"""Unit conversions at the hardware edge, against values worked out by hand from the ROBOTIS e-manual."""

import math

import pytest

from models.control_table import (
    counts_to_rad,
    firmware_gain_to_si,
    gains_from_registers,
    rad_to_counts,
    registers_from_gains,
    si_gain_to_firmware,
)
from models.units import rpm_to_rad_s


def test_encoder_zero_is_count_2048_and_a_quarter_turn_is_1024_counts():
    assert rad_to_counts(0.0) == 2048
    assert rad_to_counts(math.pi / 2) == pytest.approx(3072)
    assert counts_to_rad(1024) == pytest.approx(-math.pi / 2)


def test_register_gains_follow_the_e_manual_formulas():
    # P = 32 -> Kp = 4; I = 2048 -> Ki = 1000; D = 250 -> Kd = 1.
    assert gains_from_registers(32, 2048, 250) == pytest.approx((4.0, 1000.0, 1.0))
    assert registers_from_gains(4.0, 1000.0, 1.0) == pytest.approx((32, 2048, 250))


def test_firmware_gain_of_one_is_4096_over_2pi_times_12_over_1023_volts_per_rad():
    # One PWM unit per count = (4096 / 2 pi) counts/rad x (12 V / 1023 PWM units).
    assert firmware_gain_to_si(1.0, 12.0) == pytest.approx(651.8986469 * 0.0117302053, rel=1e-8)
    assert si_gain_to_firmware(firmware_gain_to_si(3.5, 12.0), 12.0) == pytest.approx(3.5)


def test_63_rpm_is_6_597_rad_per_s():
    assert rpm_to_rad_s(63.0) == pytest.approx(6.5973446, rel=1e-7)
