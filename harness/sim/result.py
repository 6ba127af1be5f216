"""The record of one closed-loop run: :class:`RunResult`."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from harness.sim.binding import closest as _closest

if TYPE_CHECKING:
    import pandas as pd  # only for annotations: pandas loads where a table is made (0.5 s)

__all__ = ["RunResult"]


@dataclass(frozen=True)
class RunResult:
    """Recorded signals of one closed-loop run."""

    t: np.ndarray                        #: sample times [s]
    names: tuple[str, ...]               #: recorded FMU variables
    values: np.ndarray                   #: shape (len(t), len(names))
    inputs: np.ndarray                   #: inputs applied from each sample on
    input_names: tuple[str, ...]
    signals: np.ndarray                  #: controller-side signals
    signal_names: tuple[str, ...]
    status: str                          #: "ok" or "failed"
    reason: str = ""                     #: why a failed run stopped
    wall_time: float = 0.0
    track_names: tuple[str, ...] = ()    #: outputs read at every communication step
    track_t: np.ndarray = field(default_factory=lambda: np.zeros(0))      #: every communication point [s]
    track: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   #: shape (len(track_t), len(track_names))

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.names:
            return self.values[:, self.names.index(name)]
        if name in self.input_names:
            return self.inputs[:, self.input_names.index(name)]
        if name in self.signal_names:
            return self.signals[:, self.signal_names.index(name)]
        if name == "time":
            return self.t
        raise KeyError(f"run has no signal {name!r}{_closest(name, self.names + self.input_names + self.signal_names)}")

    def every_step(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, values)`` of ``name`` at every communication step where it was tracked
        (read as the recorder reads it: after the step's inputs are set), else at the
        recorded samples."""
        if name in self.track_names:
            return self.track_t, self.track[:, self.track_names.index(name)]
        return self.t, self[name]

    def stack(self, names: Iterable[str]) -> np.ndarray:
        """The signals ``names`` as columns, shape (len(t), len(names))."""
        return np.column_stack([self[n] for n in names])

    def to_dataframe(self) -> pd.DataFrame:
        """All signals as a pandas DataFrame indexed by time."""
        import pandas as pd
        data = np.column_stack([self.values, self.inputs, self.signals]) if len(self.t) else np.zeros((0, 0))
        cols = list(self.names) + list(self.input_names) + list(self.signal_names)
        df = pd.DataFrame(data, columns=cols)
        df.insert(0, "time", self.t)
        return df
