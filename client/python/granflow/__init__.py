"""granflow for Python: submit scenes to a granflow server, watch them run, fetch
and open their results.

    import granflow
    c = granflow.Client()                       # $GRANFLOW_SERVER, else 127.0.0.1:50051
    job = c.submit(preset="two-inserts-L15", depth=5, duration=50,
                   snapshot_fields=["fraction_large"])
    for snap in job.snapshots():                # reassembled numpy arrays, as they come
        print(snap.time, snap["fraction_large"].shape)
    job.wait(progress=True)
    path = job.fetch("result.h5")               # SHA-256 checked
    r = granflow.load(path)                     # xarray Datasets, observables, particles
    r.fields["fraction_large"].sel(time=40, method="nearest").plot()

Errors are granflow.GranflowError (its `code` the gRPC status code, `field`
the scene field a refusal names). The stubs come from proto/ at build time
(client/python/CMakeLists.txt); the package lives in <build>/python.

Reading results needs no stubs: the client's names are imported on first use,
so `granflow.load` also works from the source tree (client/python on the
path), as scripts/figures.py and scripts/study.py use it on a fresh clone.
"""

from .results import Result, load

_CLIENT_NAMES = ("Client", "GranflowError", "Job", "JobState", "Snapshot", "SnapshotAssembler",
                 "Stop", "TimeStepSuggestion")

__all__ = sorted(_CLIENT_NAMES + ("Result", "load"))


def __getattr__(name):
    if name in _CLIENT_NAMES:
        try:
            from . import client
        except ModuleNotFoundError as e:
            if e.name is not None and e.name.startswith("granflow.v1"):
                raise ImportError(
                    f"granflow.{name} needs the gRPC stubs generated from proto/, which this "
                    f"copy of the package ({__path__[0]}) lacks: use <build>/python (built by "
                    "`cmake --build`), where the stubs and the package are together") from e
            raise
        return getattr(client, name)
    raise AttributeError(f"module 'granflow' has no attribute {name!r}")
