"""SnapshotAssembler: parts in any order make the whole snapshot; a frame left
incomplete, or whose parts do not fit together, is dropped, never returned
half-assembled."""
import numpy as np

import granflow
from granflow.v1 import service_pb2

NX, NY = 3, 4


def parts(frame, count=2, time=None):
    """A snapshot of one field `f` (values 100 frame + row-major index) in
    `count` parts of consecutive rows, the edges on part 0."""
    values = 100.0 * frame + np.arange(NX * NY, dtype=float).reshape(NY, NX)
    rows = np.array_split(np.arange(NY), count)
    out = []
    for k, r in enumerate(rows):
        s = service_pb2.Snapshot(frame=frame, time=frame * 0.5 if time is None else time,
                                 nx=NX, ny=NY, part_index=k, part_count=count)
        if k == 0:
            s.x_edges.extend(np.arange(NX + 1) * 2.0)
            s.y_edges.extend(np.arange(NY + 1) * 2.0)
        s.fields.add(name="f", unit="1", row_begin=int(r[0]), rows=len(r),
                     values=values[r].ravel().tolist())
        out.append(s)
    return out, values


def test_parts_in_any_order_make_the_snapshot():
    a = granflow.SnapshotAssembler()
    p, values = parts(0, 3)
    assert a.feed(p[2]) is None
    assert a.feed(p[0]) is None
    snap = a.feed(p[1])
    np.testing.assert_array_equal(snap["f"], values)
    np.testing.assert_array_equal(snap.x, [1, 3, 5])
    assert snap.time == 0.0 and a.dropped == 0
    ds = snap.to_dataset()
    assert ds["f"].dims == ("y", "x") and float(ds["f"].sel(x=3, y=5)) == values[2, 1]


def test_an_incomplete_frame_is_dropped_when_a_later_one_completes():
    a = granflow.SnapshotAssembler()
    p1, _ = parts(1)
    p2, values2 = parts(2)
    assert a.feed(p1[0]) is None  # frame 1's second part never comes
    assert a.feed(p2[1]) is None
    snap = a.feed(p2[0])
    np.testing.assert_array_equal(snap["f"], values2)
    assert a.dropped == 1 and "frame 1" in a.last_problem
    # Frame 1's late part alone is not a snapshot: never frame 1 half-assembled.
    assert a.feed(p1[1]) is None and a.dropped == 1


def test_parts_that_do_not_fit_are_dropped():
    a = granflow.SnapshotAssembler()
    p, _ = parts(3)
    p[1].fields[0].row_begin = 0  # rows 0-1 twice, rows 2-3 never
    assert a.feed(p[0]) is None
    assert a.feed(p[1]) is None
    assert a.dropped == 1 and "missing or sent twice" in a.last_problem
    q, _ = parts(4)
    del q[1].fields[0].values[-1]  # a short part
    a.feed(q[0])
    assert a.feed(q[1]) is None and a.dropped == 2
    r, _ = parts(5)
    r[1].time = 99.0  # another frame's part under this number
    a.feed(r[0])
    assert a.feed(r[1]) is None and a.dropped == 3
    bad = service_pb2.Snapshot(frame=6, nx=NX, ny=NY, part_index=2, part_count=2)
    assert a.feed(bad) is None and a.dropped == 4
