"""The closed loop: a station (sim or hardware) and the controller, connected by port name only."""

from pydrake.systems.framework import Diagram, DiagramBuilder

from models.errors import IdseError


def output_port_names(system) -> set[str]:
    return {system.get_output_port(i).get_name() for i in range(system.num_output_ports())}


def input_port_names(system) -> set[str]:
    return {system.get_input_port(i).get_name() for i in range(system.num_input_ports())}


def connect_by_name(builder: DiagramBuilder, station, controller) -> None:
    """Every controller input named like a station output is fed from it; every station input from the
    controller output of the same name. A station input left unconnected is an error."""
    station_outputs = output_port_names(station)
    controller_outputs = output_port_names(controller)
    for name in sorted(input_port_names(controller)):
        if name in station_outputs:
            builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
    for name in sorted(input_port_names(station)):
        if name not in controller_outputs:
            raise IdseError(f"closed loop: station input '{name}' has no controller output of that name")
        builder.Connect(controller.GetOutputPort(name), station.GetInputPort(name))


def make_closed_loop(station: Diagram, controller: Diagram, name: str = "closed_loop") -> Diagram:
    """Station and controller in one diagram; the controller's unmatched inputs are exported."""
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station)
    builder.AddNamedSystem("controller", controller)
    connect_by_name(builder, station, controller)
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


class PortSet:
    """Named ports of a sub-system being built: exported from its own Diagram, or kept flat in a parent builder.

    The same builder function then makes either a stand-alone Diagram (``flat=False``, e.g. to swap the sim
    station for the hardware station) or parts added straight into the closed loop (``flat=True``), which
    saves the per-step cost of nested diagrams in a 1 ms loop.
    """

    def __init__(self, builder: DiagramBuilder, flat: bool) -> None:
        self.builder, self.flat = builder, flat
        self.inputs: dict[str, list] = {}
        self.outputs: dict[str, object] = {}

    def export_input(self, port, name: str) -> None:
        if not self.flat:
            if name in self.inputs:
                self.builder.ConnectInput(name, port)
            else:
                self.builder.ExportInput(port, name)
        self.inputs.setdefault(name, []).append(port)

    def export_output(self, port, name: str) -> None:
        if name in self.outputs:
            raise ValueError(f"output '{name}' exported twice")
        if not self.flat:
            self.builder.ExportOutput(port, name)
        self.outputs[name] = port


def connect_flat(builder: DiagramBuilder, station: PortSet, controller: PortSet) -> None:
    """``connect_by_name`` for sub-systems added flat into one builder."""
    for name, ports in sorted(controller.inputs.items()):
        if name in station.outputs:
            for port in ports:
                builder.Connect(station.outputs[name], port)
    for name, ports in sorted(station.inputs.items()):
        if name not in controller.outputs:
            raise IdseError(f"closed loop: station input '{name}' has no controller output of that name")
        for port in ports:
            builder.Connect(controller.outputs[name], port)
