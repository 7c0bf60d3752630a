"""The SITL's truth as a file (`quadstack sitl --truth FILE`): where the simulated vehicles really are, which no
vehicle reports over MAVLink, so that a flight over MAVLink can be judged on it (quadstack/formation_truth.py).

JSON lines, one every RECORD_PERIOD_S of simulated time: {"t": the vehicles' clock (s, their time_boot_ms /
1000), "positions": every vehicle's true position in system-id order (m, K_E), "least_m": the least true
centre distance of two vehicles over every control step since the previous line (m), "pair": their system
ids}. Each line is flushed, so the file can be read while the SITL runs.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RECORD_PERIOD_S = 0.1  # s of simulated time between lines


class TruthRecorder:
    """Writes the truth of vehicles system_ids (one true position each per `record`) to path."""

    def __init__(self, path: Path, system_ids: list[int], period_s: float = RECORD_PERIOD_S):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w")
        self.system_ids, self.period_s = list(system_ids), period_s
        self._pairs = np.triu_indices(len(system_ids), 1)
        self._next_s = 0.0
        self._least, self._pair = np.inf, None

    def record(self, time_s: float, positions: np.ndarray) -> None:
        """One control step: time_s the vehicles' clock (s), positions N x 3 (m, K_E)."""
        i, j = self._pairs
        if len(i):
            d = np.linalg.norm(positions[i] - positions[j], axis=1)
            k = int(np.argmin(d))
            if d[k] < self._least:
                self._least, self._pair = float(d[k]), [self.system_ids[i[k]], self.system_ids[j[k]]]
        if time_s + 1e-9 < self._next_s:
            return
        self._next_s = time_s + self.period_s
        line = {"t": round(time_s, 3), "positions": np.round(positions, 4).tolist(),
                "least_m": round(self._least, 4) if self._pair else None, "pair": self._pair}
        self._file.write(json.dumps(line) + "\n")
        self._file.flush()
        self._least, self._pair = np.inf, None

    def close(self) -> None:
        self._file.close()


@dataclass
class Truth:
    """A truth file read back: t (T,, s), positions (T x N x 3, m), least (T,, m; NaN on the first line with one
    vehicle), pairs (T x 2 system ids, -1 where none)."""

    t: np.ndarray
    positions: np.ndarray
    least: np.ndarray
    pairs: np.ndarray

    @classmethod
    def read(cls, path: Path) -> "Truth":
        """ValueError if the file holds no line; a last line cut short (the SITL still writing) is left out."""
        rows = []
        for text in Path(path).read_text().splitlines():
            try:
                rows.append(json.loads(text))
            except json.JSONDecodeError:
                break
        if not rows:
            raise ValueError(f"{path}: no truth recorded")
        return cls(np.array([r["t"] for r in rows]), np.array([r["positions"] for r in rows], float),
                   np.array([np.nan if r["least_m"] is None else r["least_m"] for r in rows]),
                   np.array([r["pair"] or [-1, -1] for r in rows], int))
