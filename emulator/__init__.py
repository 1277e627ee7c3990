"""Virtual hardware: a simulated free-base arm behind the servos' serial protocol and the IMU link, on a pty."""

from emulator.emulator import Emulator, EmulatorPorts

__all__ = ["Emulator", "EmulatorPorts"]
