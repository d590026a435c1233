"""Opening a result file (docs/output.md; docs/measurements.md).

    r = granflow.load("result.h5")
    r.fields            # xarray Dataset: every binned field over (time, y, x)
    r.averages          # xarray Dataset: window means with sem, half_width, count over (window, y, x)
    r.observables       # pandas DataFrame, one column per observable, indexed by time
    r.series("exit_difference")  # one observable on its own times, its fit in .attrs
    r.particles         # h5py datasets, read when sliced (frames x N x 3 and per grain)
    r.escapes           # pandas DataFrame, one row per escape (channel runs)
    r.scene             # the scene JSON as a dict

    granflow.load("result.h5", until=375)   # the run as if it had stopped at t = 375

Times are in sqrt(d_p/g), lengths in d_p; each variable keeps its unit in
attrs["unit"]. The file stays open for the particles until close().
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional, Union

import h5py
import numpy as np


def _unit(obj) -> str:
    u = obj.attrs.get("unit", b"")
    return u.decode() if isinstance(u, bytes) else str(u)


def _centres(edges: np.ndarray) -> np.ndarray:
    return 0.5 * (edges[1:] + edges[:-1])


class Result:
    """A granflow result (or summary) file, opened read-only.

    until: the run read as if it had stopped at that time: the frames, the
    observables and the escapes up to it, the averaging windows that closed by
    it (a window whose last frame is later is left out). Attributes computed
    by the engine over the whole run (an observable's fit) stay as they are.
    The particle frames are not cut."""

    def __init__(self, path: Union[str, os.PathLike], until: Optional[float] = None):
        self.path = os.fspath(path)
        self.until = None if until is None else float(until)
        self._file = h5py.File(self.path, "r")
        self._fields = None
        self._averages = None
        self._observables = None

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "Result":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def file(self) -> h5py.File:
        return self._file

    @property
    def scene(self) -> Dict[str, Any]:
        text = self._file["parameters/scene"][()]
        return json.loads(text.decode() if isinstance(text, bytes) else text)

    def _grid(self, group) -> Dict[str, np.ndarray]:
        x = np.asarray(group.attrs["x_edges"], dtype=np.float64)
        y = np.asarray(group.attrs["y_edges"], dtype=np.float64)
        return {"x": _centres(x), "y": _centres(y), "x_edge": x, "y_edge": y}

    @property
    def fields(self):
        """The binned fields per frame: an xarray Dataset over (time, y, x),
        the bin centres as coordinates (edges as x_edge, y_edge), each field's
        unit in its attrs. None for a run without binned fields."""
        if self._fields is None and "fields" in self._file:
            import xarray as xr
            g = self._file["fields"]
            grid = self._grid(g)
            data, time = {}, None
            for name, group in g.items():
                if not isinstance(group, h5py.Group) or "value" not in group:
                    continue
                t = group["time"][()]
                if time is None:
                    time = t
                data[name] = (("time", "y", "x"), group["value"][()], {"unit": _unit(group["value"])})
            self._fields = xr.Dataset(
                data, coords={"time": ("time", time if time is not None else np.zeros(0),
                                       {"unit": "sqrt(d_p/g)"}),
                              "x": ("x", grid["x"], {"unit": "d_p"}),
                              "y": ("y", grid["y"], {"unit": "d_p"}),
                              "x_edge": ("x_edge", grid["x_edge"], {"unit": "d_p"}),
                              "y_edge": ("y_edge", grid["y_edge"], {"unit": "d_p"})},
                attrs={k: _attr(v) for k, v in g.attrs.items() if k not in ("x_edges", "y_edges")})
            if self.until is not None:
                self._fields = self._fields.isel(time=self._fields["time"].values <= self._cut())
        return self._fields

    def _cut(self) -> float:
        # A frame's time is a multiple of dt written in floating point.
        return self.until + 1e-9 * max(1.0, abs(self.until))

    @property
    def averages(self):
        """The window averages: an xarray Dataset over (window, y, x) with, per
        field, its mean (named as the field), `<field>_sem`, `<field>_half_width`
        and `<field>_count`; `t_first`, `t_last`, `samples` per window; the
        means derived from the window's means (shear_rate_of_mean, ...) as
        they are; the scalars computed from a window's mean, written beside it,
        under their path: averages["solids_fraction/free_surface/theta_left_deg"].
        None without averages."""
        if self._averages is None and "fields_average" in self._file:
            import xarray as xr
            g = self._file["fields_average"]
            grid = self._grid(g)
            data: Dict[str, Any] = {}
            windows = None
            for name, group in g.items():
                if not isinstance(group, h5py.Group) or "mean" not in group:
                    continue
                unit = _unit(group["mean"])
                data[name] = (("window", "y", "x"), group["mean"][()], {"unit": unit})
                for part in ("sem", "half_width", "count"):
                    if part in group:
                        data[f"{name}_{part}"] = (("window", "y", "x"), group[part][()],
                                                  {"unit": unit if part != "count" else "1"})
                if windows is None and "t_first" in group:
                    windows = {k: group[k][()] for k in ("t_first", "t_last", "samples")
                               if k in group}
                # Scalars of the window's mean beside it (the free surface's
                # angles of the mean solids fraction), one value per window.
                for sub, beside in group.items():
                    if not isinstance(beside, h5py.Group):
                        continue
                    attrs = {k: _attr(v) for k, v in beside.attrs.items()}
                    for leaf, ds in beside.items():
                        if isinstance(ds, h5py.Dataset) and ds.ndim == 1:
                            data[f"{name}/{sub}/{leaf}"] = (("window",), ds[()],
                                                            {**attrs, "unit": _unit(ds)})
            coords = {"x": ("x", grid["x"], {"unit": "d_p"}), "y": ("y", grid["y"], {"unit": "d_p"}),
                      "x_edge": ("x_edge", grid["x_edge"], {"unit": "d_p"}),
                      "y_edge": ("y_edge", grid["y_edge"], {"unit": "d_p"})}
            for k, v in (windows or {}).items():
                coords[k] = ("window", v, {"unit": "sqrt(d_p/g)" if k != "samples" else "1"})
            self._averages = xr.Dataset(
                data, coords=coords,
                attrs={k: _attr(v) for k, v in g.attrs.items() if k not in ("x_edges", "y_edges")})
            if self.until is not None and "t_last" in self._averages.coords:
                closed = self._averages["t_last"].values <= self._cut()
                self._averages = self._averages.isel(window=closed)
        return self._averages

    @property
    def observables(self):
        """Every /observables/<name> as a column of a pandas DataFrame indexed by
        time (the frames'), with `step`; units in df.attrs["units"]."""
        if self._observables is None:
            import pandas as pd
            g = self._file["observables"]
            columns: Dict[str, np.ndarray] = {}
            units: Dict[str, str] = {}
            time = step = None
            for name, group in g.items():
                if not isinstance(group, h5py.Group) or "value" not in group:
                    continue
                v = group["value"][()]
                if v.ndim != 1:
                    continue
                if time is None:
                    time, step = group["time"][()], group["step"][()]
                if len(v) != len(time):
                    continue
                columns[name] = v
                units[name] = _unit(group["value"])
            df = pd.DataFrame(columns, index=pd.Index(time if time is not None else [], name="time"))
            if step is not None:
                df.insert(0, "step", step)
            df.attrs["units"] = units
            if self.until is not None:
                df = df[df.index.values <= self._cut()]
                df.attrs["units"] = units
            self._observables = df
        return self._observables

    def series(self, name: str):
        """One observable as a pandas Series indexed by its own times, its
        unit and the group's attributes (a fit, a definition) in .attrs; None
        when the file has no /observables/<name>."""
        if f"observables/{name}" not in self._file:
            return None
        import pandas as pd
        g = self._file[f"observables/{name}"]
        if g["value"].ndim != 1 or g["value"].shape != g["time"].shape:
            raise ValueError(f"{self.path}: observables/{name} is not one value per time "
                             f"(value {g['value'].shape}, time {g['time'].shape})")
        s = pd.Series(g["value"][()], index=pd.Index(g["time"][()], name="time"), name=name)
        if self.until is not None:
            s = s[s.index.values <= self._cut()]
        s.attrs.update(self.observable_attrs(name))
        s.attrs["unit"] = _unit(g["value"])
        return s

    def observable_attrs(self, name: str) -> Dict[str, Any]:
        """The attributes of one observable (the exit region's fit on
        exit_difference: fit_a, fit_b and their limits)."""
        return {k: _attr(v) for k, v in self._file[f"observables/{name}"].attrs.items()}

    @property
    def particles(self) -> Dict[str, h5py.Dataset]:
        """The particles, lazily: h5py datasets read when sliced: position,
        velocity, angular_velocity (frames x N x 3; their `time` as
        position_time, ...), id, species, diameter, mass (per grain). Empty for a
        summary (it has no particle frames)."""
        out: Dict[str, h5py.Dataset] = {}
        if "particles/all" not in self._file:
            return out
        g = self._file["particles/all"]
        for name, obj in g.items():
            if isinstance(obj, h5py.Group) and "value" in obj:
                out[name] = obj["value"]
                out[name + "_time"] = obj["time"]
            elif isinstance(obj, h5py.Dataset):
                out[name] = obj
        return out

    @property
    def escapes(self):
        """One row per grain escaping the feed stream's edges (time, id, species,
        edge, x, y, vx, surface); None without escapes."""
        if "escapes" not in self._file:
            return None
        import pandas as pd
        g = self._file["escapes"]
        df = pd.DataFrame({k: g[k][()] for k in g.keys() if isinstance(g[k], h5py.Dataset)})
        if self.until is not None and "time" in df:
            df = df[df["time"].values <= self._cut()].reset_index(drop=True)
        df.attrs.update({k: _attr(v) for k, v in g.attrs.items()})
        return df


def _attr(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.dtype.kind in "SO":
        return [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
    if isinstance(v, np.ndarray) and v.size == 1:
        return v.item()
    return v


def load(path: Union[str, os.PathLike], until: Optional[float] = None) -> Result:
    """Opens a result (or summary) file: see Result (until: read it as if the
    run had stopped then)."""
    return Result(path, until)
