"""The base measurement from the overhead camera, as a Drake LeafSystem.

Until a vision source is configured, every ``base.*`` output carries NaN ("not measured") and the
``base.measured`` flag output is 0. A source is any object with ``latest() -> dict | None`` giving the newest
estimate by port name (e.g. ``{"base.mark_position": [x, y]}``, SI); it is polled each bus period without
blocking, and the flag turns 1 from the first estimate on.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

BASE_OUTPUT_SIZES: dict[str, int] = {"base.mark_position": 2, "base.yaw_measured": 1}
"""Sizes of the base measurements a station may export (``diagrams.ports`` names which it does)."""


class CameraBaseSystem(LeafSystem):
    """``base.*`` outputs named in ``names`` (NaN until measured) and the flag ``base.measured``."""

    def __init__(self, names, period_s: float, source=None) -> None:
        super().__init__()
        unknown = [n for n in names if n not in BASE_OUTPUT_SIZES]
        if unknown:
            raise ValueError(f"camera system: no size known for base output(s) {unknown}")
        self.source = source
        self._groups = {}
        for name in names:
            group = self.DeclareDiscreteState(np.full(BASE_OUTPUT_SIZES[name], np.nan))
            self.DeclareStateOutputPort(name, group)
            self._groups[name] = group
        self._flag = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("base.measured", self._flag)
        if source is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._poll)

    def _poll(self, context, discrete_state) -> None:
        estimate = self.source.latest()
        if not estimate:
            return
        for name, group in self._groups.items():
            if name in estimate:
                discrete_state.set_value(group, np.asarray(estimate[name], dtype=float))
        discrete_state.set_value(self._flag, [1.0])
