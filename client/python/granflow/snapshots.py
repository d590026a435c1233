"""Snapshots of a running job's binned fields: the parts the server streams
reassembled into numpy arrays (Snapshot, SnapshotAssembler)."""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Mapping, Optional

import numpy as np

# A snapshot larger than this many bins is refused rather than allocated.
_MAX_SNAPSHOT_BINS = 10_000_000


@dataclasses.dataclass
class Snapshot:
    """The binned fields of one frame, whole: each field ny x nx (y outer), the
    bin edges in d_p, the time in sqrt(d_p/g)."""

    frame: int
    time: float
    x_edges: np.ndarray
    y_edges: np.ndarray
    fields: Dict[str, np.ndarray]
    units: Dict[str, str]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    @property
    def x(self) -> np.ndarray:
        """Bin centres in x."""
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def y(self) -> np.ndarray:
        return 0.5 * (self.y_edges[1:] + self.y_edges[:-1])

    def to_dataset(self):
        """The snapshot as an xarray Dataset (coordinates y, x; units as attributes)."""
        import xarray as xr
        data = {name: (("y", "x"), v, {"unit": self.units.get(name, "")})
                for name, v in self.fields.items()}
        return xr.Dataset(data, coords={"x": self.x, "y": self.y},
                          attrs={"frame": self.frame, "time": self.time})


class SnapshotAssembler:
    """Puts snapshots back together from their parts (a field too large for one
    message comes in row ranges over several events, the bin edges on part 0).
    feed() returns a Snapshot once every part of its frame has come, in any
    order, and every field's rows are covered once; a frame left incomplete
    when a later frame completes, or one whose parts do not fit together, is
    dropped (counted in `dropped`, the reason in `last_problem`), never
    returned half-assembled."""

    def __init__(self) -> None:
        self._pending: Dict[int, Dict[int, Any]] = {}
        self.dropped = 0
        self.last_problem = ""

    def feed(self, part) -> Optional[Snapshot]:
        count = part.part_count or 1
        if part.part_index >= count:
            return self._drop(part.frame, f"part {part.part_index} of {count}")
        parts = self._pending.setdefault(part.frame, {})
        parts[part.part_index] = part
        if len(parts) < count:
            return None
        del self._pending[part.frame]
        # Frames before this one that are still incomplete will not complete.
        for frame in [f for f in self._pending if f < part.frame]:
            self._drop(frame, "incomplete when a later frame completed")
        try:
            return self._assemble(parts, count)
        except ValueError as e:
            return self._drop(part.frame, str(e))

    def _drop(self, frame: int, why: str) -> None:
        self._pending.pop(frame, None)
        self.dropped += 1
        self.last_problem = f"snapshot of frame {frame} dropped: {why}"
        return None

    @staticmethod
    def _assemble(parts: Mapping[int, Any], count: int) -> Snapshot:
        first = parts[0]
        nx, ny = first.nx, first.ny
        if nx == 0 or ny == 0 or nx * ny > _MAX_SNAPSHOT_BINS:
            raise ValueError(f"{nx} x {ny} bins")
        if len(first.x_edges) != nx + 1 or len(first.y_edges) != ny + 1:
            raise ValueError("bin edges do not fit nx, ny")
        fields: Dict[str, np.ndarray] = {}
        covered: Dict[str, np.ndarray] = {}
        units: Dict[str, str] = {}
        for k in range(count):
            p = parts[k]
            if p.nx != nx or p.ny != ny or p.time != first.time:
                raise ValueError(f"part {k} has another grid or time")
            for f in p.fields:
                if f.row_begin + f.rows > ny or len(f.values) != f.rows * nx:
                    raise ValueError(f"field {f.name!r}: rows {f.row_begin}+{f.rows} of {ny}, "
                                     f"{len(f.values)} values")
                if f.name not in fields:
                    fields[f.name] = np.full((ny, nx), np.nan)
                    covered[f.name] = np.zeros(ny, dtype=np.int32)
                    units[f.name] = f.unit
                rows = slice(f.row_begin, f.row_begin + f.rows)
                fields[f.name][rows] = np.asarray(f.values, dtype=np.float64).reshape(f.rows, nx)
                covered[f.name][rows] += 1
        for name, c in covered.items():
            if not np.all(c == 1):
                raise ValueError(f"field {name!r}: rows {np.flatnonzero(c != 1).tolist()[:5]} "
                                 "missing or sent twice")
        return Snapshot(int(first.frame), float(first.time), np.asarray(first.x_edges),
                        np.asarray(first.y_edges), fields, units)
