"""The log of one run (simulation, emulated hardware or hardware): equal-length named columns, time first.

Shared ground for the stations that fill it and the reports that write and reduce it (``idse.report.logs``).
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.errors import IdseError


@dataclass
class RunLog:
    """Sampled signals of one run: equal-length columns (the first is time "t"), active joints, metadata."""

    columns: dict[str, np.ndarray]
    joint_names: list[str]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Convert columns to 1-D float arrays and check the contract, so every writer can rely on it."""
        if not self.columns or next(iter(self.columns)) != "t":
            raise IdseError("run log: the first column must be 't'")
        cols = {}
        for name, values in self.columns.items():
            arr = np.asarray(values, dtype=float).reshape(-1)
            cols[str(name)] = arr
        n = len(cols["t"])
        for name, arr in cols.items():
            if len(arr) != n:
                raise IdseError(f"run log: column '{name}' has {len(arr)} samples, 't' has {n}")
        self.columns = cols
        self.joint_names = [str(j) for j in self.joint_names]

    @property
    def t(self) -> np.ndarray:
        """Sample times, s."""
        return self.columns["t"]

    def __len__(self) -> int:
        return len(self.columns["t"])

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name``; an IdseError names it if the log lacks it."""
        try:
            return self.columns[name]
        except KeyError:
            raise IdseError(f"run log: no column '{name}'") from None

    def has(self, *names: str) -> bool:
        """Whether every column in ``names`` is present."""
        return all(n in self.columns for n in names)
