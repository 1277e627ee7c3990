"""Serial I/O at the hardware edge: Dynamixel bus, IMU link, camera; raw units only here."""
