"""``idse hardware read``: one servo's whole control table, decoded (raw value, and SI where it has a unit)."""

import argparse
import json

NAME = "read"
HELP = "read one servo's control table and print every register, raw and decoded"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this action."""
    p.add_argument("--port", required=True, help="serial device or pyserial URL (socket://...)")
    p.add_argument("--id", type=int, required=True, dest="servo_id", help="servo ID (1..253)")
    p.add_argument("--baud", type=int, default=1_000_000, help="bits per second (default 1000000)")
    p.add_argument("--timeout", type=float, default=0.05, metavar="S", help="seconds to wait for the answer")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def decoded(name: str, raw: int):
    """(value, unit) of a register in SI or plain units, or (None, '') where the raw value is the meaning."""
    import models.control_table as ct

    if name in ("present_position", "goal_position"):
        return ct.counts_to_rad(raw), "rad"
    if name == "present_speed":
        return ct.speed_to_rad_s(raw), "rad/s"
    if name == "moving_speed":
        return raw * ct.RAD_S_PER_SPEED_UNIT, "rad/s"
    if name == "present_load":
        return ct.load_to_fraction(raw), "of max torque"
    if name in ("present_voltage", "min_voltage_limit", "max_voltage_limit"):
        return ct.voltage_to_volts(raw), "V"
    if name == "current":
        return ct.current_to_amps(raw), "A"
    if name == "goal_torque":
        return ct.goal_torque_to_amps(raw), "A"
    if name in ("torque_limit", "max_torque"):
        return raw / ct.SIGNED_MAGNITUDE_MAX, "of max torque"
    if name == "baud_rate":
        return ct.baud_from_register(raw), "bps"
    if name == "return_delay_time":
        return raw * ct.RETURN_DELAY_S_PER_UNIT, "s"
    if name in ("p_gain", "i_gain", "d_gain"):
        kp, ki, kd = ct.gains_from_registers(raw, raw, raw)
        return {"p_gain": kp, "i_gain": ki, "d_gain": kd}[name], "firmware units"
    if name == "model_number":
        return ct.MODEL_NAMES.get(raw, "unknown"), ""
    return None, ""


def run(args: argparse.Namespace) -> int:
    """Read and print the table."""
    from hardware_interface.dynamixel_bus import DynamixelBus, model_name
    from models.control_table import TABLE_SIZE, registers_of

    with DynamixelBus(args.port, args.baud, timeout_s=args.timeout) as bus:
        model = bus.read(args.servo_id, "model_number")
        table = bus.read_block(args.servo_id, 0, TABLE_SIZE)
    rows = []
    for reg in registers_of(model):
        raw = int.from_bytes(table[reg.address:reg.address + reg.size], "little")
        value, unit = decoded(reg.name, raw)
        rows.append({"name": reg.name, "address": reg.address, "size": reg.size, "access": reg.access, "raw": raw,
                     "value": value, "unit": unit})
    if args.json:
        print(json.dumps({"port": args.port, "baud": args.baud, "id": args.servo_id, "model_number": model,
                          "model": model_name(model), "registers": rows}, indent=2))
        return 0
    print(f"servo {args.servo_id} on {args.port}: {model_name(model)} (model {model})")
    for r in rows:
        value = "" if r["value"] is None else (f"{r['value']:.6g} {r['unit']}" if isinstance(r["value"], float)
                                               else f"{r['value']} {r['unit']}")
        print(f"  {r['address']:3d}  {r['name']:<27s} {r['access']:<2s} {r['raw']:6d}  {value}".rstrip())
    return 0
