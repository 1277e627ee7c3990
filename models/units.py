"""Unit conversions, in one place. SI inside; these are used only at the edges (reports, hardware, sensors)."""

import math

DEG_PER_RAD = 180.0 / math.pi
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
STANDARD_GRAVITY = 9.80665
"""m/s^2 per g (CGPM 1901), used to express accelerometer readings in g."""


def deg(rad: float):
    """Radians to degrees (works on numpy arrays too)."""
    return rad * DEG_PER_RAD


def rad(degrees: float):
    """Degrees to radians (works on numpy arrays too)."""
    return degrees / DEG_PER_RAD


def rpm_to_rad_s(rpm: float):
    return rpm * RPM_TO_RAD_S


def rad_s_to_rpm(w: float):
    return w / RPM_TO_RAD_S


# --- Dynamixel MX (Protocol 1.0) raw units: the hardware edge and the sensor models that mimic it. ---
# Sources: ROBOTIS e-manual, MX-64T / MX-106T control table (DESIGN.md section 4).

ENCODER_COUNTS_PER_REV = 4096
"""12-bit absolute encoder over 360 deg."""
ENCODER_CENTER_COUNT = 2048
"""Goal/present position of the joint's zero angle. ASSUMED: the horn is mounted so 2048 (180 deg) is zero."""
SPEED_RPM_PER_UNIT = 0.114
"""Moving/present speed register: about 0.114 rpm per unit, bit 10 = direction."""
CURRENT_A_PER_UNIT = 0.0045
"""Present current (addr 68): 4.5 mA x (value - 2048); goal torque (addr 71): 4.5 mA per unit, bit 10 = direction."""
VOLTAGE_V_PER_UNIT = 0.1
"""Present voltage (addr 42) in 0.1 V."""
FIRMWARE_PWM_FULL_SCALE = 1023.0
"""Firmware PID output at full supply voltage. ASSUMED: the MX firmware's PWM output range (0..1023)."""


def rad_to_counts(angle):
    """Joint angle in rad to the raw position register (not rounded or clipped)."""
    return ENCODER_CENTER_COUNT + angle * ENCODER_COUNTS_PER_REV / (2.0 * math.pi)


def counts_to_rad(counts):
    """Raw position register to joint angle in rad."""
    return (counts - ENCODER_CENTER_COUNT) * 2.0 * math.pi / ENCODER_COUNTS_PER_REV


def gains_from_registers(p_reg: float, i_reg: float, d_reg: float) -> tuple[float, float, float]:
    """MX firmware (Kp, Ki, Kd) from the P/I/D gain registers: Kp = P/8, Ki = I*1000/2048, Kd = D*4/1000."""
    return p_reg / 8.0, i_reg * 1000.0 / 2048.0, d_reg * 4.0 / 1000.0


def registers_from_gains(kp: float, ki: float, kd: float) -> tuple[float, float, float]:
    """Inverse of ``gains_from_registers`` (not rounded; the registers hold integers 0..254)."""
    return kp * 8.0, ki * 2048.0 / 1000.0, kd * 1000.0 / 4.0


def firmware_gain_to_si(gain: float, supply_voltage: float) -> float:
    """A firmware gain (PWM units per count, per count-second or count/second) in volts per rad (resp. rad s, rad/s).

    The firmware acts on errors in encoder counts and outputs PWM duty in 1/1023 of the supply voltage.
    """
    return gain * (ENCODER_COUNTS_PER_REV / (2.0 * math.pi)) * (supply_voltage / FIRMWARE_PWM_FULL_SCALE)


def si_gain_to_firmware(gain: float, supply_voltage: float) -> float:
    """Inverse of ``firmware_gain_to_si``."""
    return gain / ((ENCODER_COUNTS_PER_REV / (2.0 * math.pi)) * (supply_voltage / FIRMWARE_PWM_FULL_SCALE))
SIGNED_MAGNITUDE_MAX = 1023.0
"""Largest magnitude of the MX signed-magnitude registers (speed, load, goal torque: bits 0-9, bit 10 = sign)."""
