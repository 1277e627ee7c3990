"""The loop's one read of the servos, on either protocol (``hardware_interface.codec``): what each cycle asks of
each servo (``read_request``, ``loop_read_requests``), each servo's contiguous block, the status packets' time on
the wire, and the instant each joint's servo answers in a cycle.
"""

from typing import TYPE_CHECKING

import numpy as np

from hardware_interface.codec import codec_for
from hardware_interface.protocol import wire_time_s
from models.servo_tables import ServoTable, table_for

if TYPE_CHECKING:
    from hardware_interface.bus_system import ServoLayout


def read_blocks(request: dict[int, list[str]], tables: dict[int, ServoTable]) -> list[tuple[int, int, int]]:
    """(id, address, length) of each servo's contiguous block of ``request`` (its table's layout)."""
    blocks = []
    for sid, names in request.items():
        regs = [tables[sid].register(n) for n in names]
        start = min(r.address for r in regs)
        blocks.append((sid, start, max(r.address + r.size for r in regs) - start))
    return blocks


def _tables(layout: "ServoLayout", request) -> dict[int, ServoTable]:
    return {sid: layout.table(sid) for sid in request}


def read_wire_time_s(request: dict[int, list[str]], baud: float, layout: "ServoLayout | None" = None,
                     fast: bool = False) -> float:
    """s on the wire of the status packets answering the loop read ``request`` (one contiguous block per servo;
    without ``layout`` Protocol 1.0 MX servos)."""
    tables = _tables(layout, request) if layout is not None else {sid: table_for(320) for sid in request}
    protocol = next(iter(tables.values())).protocol if tables else 1
    _, status = codec_for(protocol).group_read(read_blocks(request, tables), fast)
    return wire_time_s(sum(status), baud)


def sample_offsets_s(layout: "ServoLayout", request: dict[int, list[str]], baud: float,
                     return_delays: dict[int, float], fast: bool = False) -> np.ndarray:
    """s from a cycle's start to the instant each active joint's servo answers the cycle's read, taken as the
    instant its registers are sampled (ASSUMED the start of its status packet, or of its part of a Fast Sync Read):
    the SYNC_WRITE of the goals and the read instruction on the wire, then, servo by servo in answer order, its
    return delay and the status packets of the servos before it. A hardware row stamped t was measured at t plus
    this (docs/statistics.md)."""
    codec = codec_for(layout.protocol)
    goal = layout.table(layout.powered[0]).register("goal_position")
    write = len(codec.sync_write_packet(goal.address, goal.size, {sid: bytes(goal.size) for sid in layout.powered}))
    blocks = read_blocks(request, _tables(layout, request))
    instruction, status = codec.group_read(blocks, fast)
    elapsed = wire_time_s(write + len(instruction), baud)
    at = {}
    for (sid, _, _), length in zip(blocks, status):
        elapsed += return_delays.get(sid, 0.0)
        at[sid] = elapsed
        elapsed += wire_time_s(length, baud)
    return np.array([at[sid] for sid in layout.ids])


def read_request(layout: "ServoLayout", current: bool = True) -> dict[int, list[str]]:
    """The loop's read request: every powered servo's status block (its error bits reveal faults of held servos);
    the current register (on Protocol 1.0 it stretches the block from 8 to 34 bytes) only of the active joints'
    servos, and only with ``current``."""
    return {sid: layout.table(sid).loop_names(current and sid in layout.ids) for sid in layout.powered}


def loop_read_requests(layout: "ServoLayout", current: bool, command_mode: str) -> list[dict[int, list[str]]]:
    """The loop's read requests cycle after cycle: ``read_request``, and in a current-mode run each servo's mode
    register where it can change while torque is on (Protocol 1.0: torque control mode, 70, RAM). Next to the block
    (after the current register, 68-69) it is read every cycle; elsewhere it would stretch the block from 8 to 35
    bytes, 1.6 ms for six servos at 1 Mbps, so each cycle reads it of one of those servos in turn. Returns the first
    cycle's request (every servo's mode: the hand-over to torque mode is confirmed at once), then the turns (the
    list repeats from its second entry); one request when nothing turns."""
    request = read_request(layout, current)
    checked = [sid for sid in layout.ids if layout.table(sid).mode_check is not None] \
        if command_mode == "current" else []
    if not checked:
        return [request]

    def with_mode(ids) -> dict[int, list[str]]:
        return {sid: [*names, layout.table(sid).mode_check[0]] if sid in ids else names
                for sid, names in request.items()}

    tables = {sid: layout.table(sid) for sid in request}
    length = {sid: block[2] for sid, block in zip(request, read_blocks(request, tables))}
    extended = {sid: block[2] for sid, block in zip(request, read_blocks(with_mode(checked), tables))}
    always = [sid for sid in checked if extended[sid] - length[sid] <= 1]
    turns = [sid for sid in checked if sid not in always]
    return [with_mode(checked)] + [with_mode([*always, sid]) for sid in turns] if turns else [with_mode(checked)]


def longest_request(requests: list[dict[int, list[str]]], layout: "ServoLayout") -> dict[int, list[str]]:
    """Of ``loop_read_requests``' turns (the first cycle's apart), the one with the most status bytes: what the
    start-up's bus-cycle measurement reads, as the loop's cycle at its longest (the first cycle is a one-off)."""
    turns = requests[1:] or requests
    return max(turns, key=lambda r: read_wire_time_s(r, 1e6, layout))
