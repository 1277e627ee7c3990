"""What start-up checks before torque goes on, beyond the servos' presence and models (``bus_startup``): the USB
adapter's latency timer (before any packet), the servos' configuration (``servo_config``, written with
``--configure``), the measured bus cycle against the period (``bus_cycle``) and the move to start's current budget
(``planning``'s inverse dynamics, through the caller). Each finding is kept for ``summary.json``; a problem is a
one-line ``IdseError`` raised before torque goes on, so the arm session ends with torque off and the run with
exit status 2.
"""

from dataclasses import dataclass

from hardware_interface.bus_cycle import CycleMeasurement, measure_cycle
from hardware_interface.errors import BusError
from hardware_interface.safety import HardwareSettings
from hardware_interface.servo_config import ConfigReport, check_configuration
from hardware_interface.usb_latency import UsbLatency, check_usb_latency
from models.errors import IdseError
from models.parameters import ArmParameters


def usb_latency_or_refuse(port: str, settings: HardwareSettings, serial_port=None) -> UsbLatency:
    """The adapter's latency timer, lowered to ``hardware.usb_latency_ms`` where permitted (``set_usb_latency``);
    an IdseError naming the fix when it stays above. Sends nothing on the bus."""
    found = check_usb_latency(port, settings.sysfs_root, settings.usb_latency_ms, settings.set_usb_latency,
                              serial_port)
    if found.problem:
        raise IdseError(found.problem)
    return found


@dataclass
class StartupChecks:
    """The checks of one start-up and what they found (``as_dict`` for the summary)."""

    params: ArmParameters
    settings: HardwareSettings
    period_s: float
    configure: bool = False
    usb: UsbLatency | None = None
    config: ConfigReport | None = None
    cycle: CycleMeasurement | None = None
    move_budget: object = None
    """The move to start's ``planning.current_budget.CurrentBudget``, when there is a move."""

    def configuration(self, bus, layout) -> None:
        """The servos' EEPROM checked (and with ``configure`` written), every servo of the layout."""
        self.config = check_configuration(bus, self.params, self.settings.servos, layout.all_ids, self.configure)

    fast_lacking: list[int] | None = None
    """Protocol 2.0 with ``hardware.fast_sync_read``: the servos whose firmware lacks Fast Sync Read (empty: the
    loop reads with it), else None."""

    def fast_sync_read(self, bus, layout) -> None:
        """Protocol 2.0: read with Fast Sync Read when every powered servo has it and ``hardware.fast_sync_read``."""
        if getattr(bus, "protocol", 1) == 2 and self.settings.fast_sync_read:
            self.fast_lacking = bus.use_fast_sync_read(layout.powered)

    def bus_cycle(self, bus, layout, command_mode: str) -> None:
        """A few cycles as the loop runs them (goals of every powered servo at its present position, the loop's
        BULK_READ at its longest, ``read_timing.longest_request``), refused when the median does not fit in the cycle
        budget of the period."""
        from hardware_interface.read_timing import longest_request, loop_read_requests

        request = longest_request(loop_read_requests(layout, self.settings.read_current, command_mode), layout)
        if self.usb is not None and hasattr(bus, "set_usb_latency"):  # each read's timeout allows the adapter's timer
            bus.set_usb_latency(self.usb.ms)
        delays = sum(bus.read(sid, "return_delay_time") * layout.table(sid).return_delay_s_per_unit for sid in request)
        try:
            self.cycle = measure_cycle(bus, list(layout.powered), request, delays, period_s=self.period_s,
                                       budget=self.settings.cycle_budget)
        except BusError as e:
            raise BusError(f"bus cycle measurement before torque on: {e}") from None
        problem = self.cycle.problem()
        if problem:
            raise IdseError(problem)

    def as_dict(self) -> dict:
        return {"usb_latency": None if self.usb is None else self.usb.as_dict(),
                "configuration": None if self.config is None else self.config.as_dict(),
                "bus_cycle": None if self.cycle is None else self.cycle.as_dict(),
                "move_to_start_current": None if self.move_budget is None else self.move_budget.as_dict(),
                "configure": self.configure,
                "fast_sync_read": None if self.fast_lacking is None else {"on": not self.fast_lacking,
                                                                          "lacking": self.fast_lacking}}
