"""Opens a granflow XDMF sidecar with ParaView's legacy XDMF reader and checks
what ParaView sees. Run with pvpython (Debian's paraview + python3-paraview):

  pvpython tests/paraview_check.py OUT.xdmf --frames F --grains N --bins B
           [--average OUT.average.xdmf --windows W] [--h5 OUT.h5]

Checks, at every time step: the reader's time steps are the F frame times of
the HDF5 file; the "particles" block has N points (one vertex cell each) with
the point arrays radius, species, id, velocity (3 components) and
angular_velocity, and its points and arrays equal that frame's rows of the
HDF5 file (read with h5py, so that a HyperSlab that selects the wrong frame is
caught), radius = diameter / 2; the "fields" block is an image of B cells with
one cell array per field of /fields, equal to that frame's row. With
--average, the window-average sidecar likewise (W time steps, the means).
Exit status 0 when all hold, 1 naming the first that does not.

Headless: pvpython needs no display here; the check renders nothing, it
only reads (vtkXdmfReader through paraview.simple) and fetches the data to
the client. The test sets QT_QPA_PLATFORM=offscreen anyway, so that a
machine with a broken DISPLAY does not matter.
"""
import argparse
import os
import sys

import h5py
import numpy as np
from paraview import servermanager as sm
from paraview.simple import XDMFReader
from vtk.util.numpy_support import vtk_to_numpy


def fail(message):
    print(f"paraview_check: {message}", file=sys.stderr)
    sys.exit(1)


def expect(condition, message):
    if not condition:
        fail(message)


def blocks(data, only):
    """{name: dataset} of the leaves of a multiblock dataset. A domain of one
    collection comes back as that collection's dataset itself, named `only`."""
    if not data.IsA("vtkCompositeDataSet"):
        return {only: data}
    out = {}
    it = data.NewIterator()
    it.InitTraversal()
    while not it.IsDoneWithTraversal():
        meta = it.GetCurrentMetaData()
        name = meta.Get(data.NAME()) if meta.Has(data.NAME()) else None
        out[name] = it.GetCurrentDataObject()
        it.GoToNextItem()
    return out


def array(attributes, name, where):
    a = attributes.GetArray(name)
    expect(a is not None, f"{where}: no array '{name}'")
    return vtk_to_numpy(a)


def same(got, expected, where):
    expect(got.shape == expected.shape, f"{where}: shape {got.shape}, expected {expected.shape}")
    both_nan = np.isnan(got) & np.isnan(expected)
    expect(np.all(both_nan | (got == expected)), f"{where}: values differ from the HDF5 file")


def open_reader(path):
    expect(os.path.exists(path), f"{path}: no such file")
    reader = XDMFReader(FileNames=[path])
    times = list(reader.TimestepValues or [])
    return reader, times


def fetch(reader, t, only=None):
    reader.UpdatePipeline(t)
    return blocks(sm.Fetch(reader), only)


def check_fields(block, h5, group, frame, names, bins, dataset, where):
    expect(block is not None, f"{where}: no '{group}' block")
    expect(block.IsA("vtkImageData"), f"{where}: '{group}' is a {block.GetClassName()}")
    expect(block.GetNumberOfCells() == bins,
           f"{where}: {block.GetNumberOfCells()} cells, expected {bins}")
    cells = block.GetCellData()
    got = sorted(cells.GetArrayName(i) for i in range(cells.GetNumberOfArrays()))
    expect(got == sorted(names), f"{where}: cell arrays {got}, expected {sorted(names)}")
    for name in names:
        values = array(cells, name, where)
        expect(values.shape == (bins,), f"{where}: {name} has {values.shape} values")
        # Cells run x fastest, then y: the row-major ny x nx order of the file.
        same(values, h5[f"{group}/{name}/{dataset}"][frame].ravel(), f"{where}: {name}")


def check_main(args, h5):
    reader, times = open_reader(args.xdmf)
    expected_times = h5["particles/all/position/time"][()]
    expect(len(times) == args.frames, f"{len(times)} time steps, expected {args.frames}")
    expect(np.array_equal(np.array(times), expected_times),
           f"time steps {times} are not the file's {list(expected_times)}")
    field_names = list(h5["fields"].keys())
    diameter = h5["particles/all/diameter"][()]
    for frame, t in enumerate(times):
        where = f"t = {t}"
        data = fetch(reader, t)
        p = data.get("particles")
        expect(p is not None, f"{where}: no 'particles' block (blocks: {list(data)})")
        expect(p.GetNumberOfPoints() == args.grains,
               f"{where}: {p.GetNumberOfPoints()} particles, expected {args.grains}")
        expect(p.GetNumberOfCells() == args.grains,
               f"{where}: {p.GetNumberOfCells()} vertex cells, expected {args.grains}")
        points = vtk_to_numpy(p.GetPoints().GetData())
        same(points, h5["particles/all/position/value"][frame], f"{where}: points")
        pd = p.GetPointData()
        same(array(pd, "radius", where), diameter / 2, f"{where}: radius")
        same(array(pd, "species", where).astype(np.int64),
             h5["particles/all/species"][()].astype(np.int64), f"{where}: species")
        same(array(pd, "id", where).astype(np.int64), h5["particles/all/id"][()],
             f"{where}: id")
        for name in ("velocity", "angular_velocity"):
            same(array(pd, name, where), h5[f"particles/all/{name}/value"][frame],
                 f"{where}: {name}")
        check_fields(data.get("fields"), h5, "fields", frame, field_names, args.bins, "value",
                     where)
    print(f"paraview_check: {args.xdmf}: {len(times)} time steps, {args.grains} particles "
          f"(radius, species, id, velocity, angular_velocity), {len(field_names)} fields of "
          f"{args.bins} cells")


def check_average(args, h5):
    reader, times = open_reader(args.average)
    expect(len(times) == args.windows, f"{args.average}: {len(times)} time steps, "
           f"expected {args.windows}")
    g = h5["fields_average"]
    names = list(g.keys())
    any_field = g[names[0]]
    mid = (any_field["t_first"][()] + any_field["t_last"][()]) / 2
    expect(np.array_equal(np.array(times), mid), f"{args.average}: time steps {times} are "
           f"not the windows' mid times {list(mid)}")
    for window, t in enumerate(times):
        data = fetch(reader, t, "fields_average")
        check_fields(data.get("fields_average"), h5, "fields_average", window, names, args.bins,
                     "mean", f"{args.average}: t = {t}")
    print(f"paraview_check: {args.average}: {len(times)} windows, {len(names)} means of "
          f"{args.bins} cells")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("xdmf")
    parser.add_argument("--frames", type=int, required=True)
    parser.add_argument("--grains", type=int, required=True)
    parser.add_argument("--bins", type=int, required=True)
    parser.add_argument("--average")
    parser.add_argument("--windows", type=int)
    parser.add_argument("--h5", help="the HDF5 file (default: OUT.h5 beside OUT.xdmf)")
    args = parser.parse_args()
    h5_path = args.h5 or os.path.splitext(args.xdmf)[0] + ".h5"
    expect(os.path.exists(h5_path), f"{h5_path}: no HDF5 file beside the XDMF")
    with h5py.File(h5_path, "r") as h5:
        check_main(args, h5)
        if args.average:
            check_average(args, h5)


if __name__ == "__main__":
    main()
