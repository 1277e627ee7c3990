"""``idse emulate``: virtual hardware of the arm (servos on a Dynamixel bus, the IMU relay) on pseudo-terminals."""

import argparse
import signal
import sys
import threading

NAME = "emulate"
HELP = ("serve emulated servos and IMUs on real ptys, backed by a real-time simulation; prints the bus path (and "
        "TCP URL), then 'imu: PATH', and serves until SIGINT/SIGTERM")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    from emulator.faults import FAULT_HELP

    p.add_argument("scenario", nargs="?", metavar="SCENARIO",
                   help="scenario YAML (configuration, plant step, IMU, seed, start pose; default: the case study)")
    p.add_argument("--tcp", type=int, metavar="PORT",
                   help="also serve the bus on socket://127.0.0.1:PORT (loopback only; 0 picks a free port)")
    p.add_argument("--params", metavar="FILE",
                   help="YAML parameter file of the emulated arm (may differ from the controller's: mass, friction, "
                        "motor constants)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help=f"inject a fault: {FAULT_HELP}")
    p.add_argument("--return-delay", type=int, default=0, metavar="N",
                   help="return delay register of every servo, 2 us units (default 0; the factory value is 250)")


def run(args: argparse.Namespace) -> int:
    """Start the emulator, print where it listens, serve until a signal."""
    from diagrams.scenario import load_scenario
    from emulator import Emulator
    from emulator.faults import parse_faults
    from models.configurations import load_parameters
    from models.errors import IdseError

    faults = parse_faults(args.fault)
    if not 0 <= args.return_delay <= 254:
        raise IdseError(f"--return-delay: must lie in 0..254, got {args.return_delay}")
    if args.tcp is not None and not 0 <= args.tcp <= 65535:
        raise IdseError(f"--tcp: a port number 0..65535, got {args.tcp}")
    scenario = load_scenario(args.scenario)
    params = load_parameters(scenario.config, args.params or scenario.params_file or None)
    emulator = Emulator(scenario, params, faults, realtime=True, tcp_port=args.tcp, return_delay=args.return_delay)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        ports = emulator.start()
    except OSError as e:
        raise IdseError(f"--tcp {args.tcp}: cannot listen ({e.strerror})") from None
    try:
        print(ports.bus + (f" {ports.tcp}" if ports.tcp else ""))
        print(f"imu: {ports.imu}")
        sys.stdout.flush()
        while not done.wait(0.2):
            pass
    finally:
        emulator.stop()
    return 0
