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
"""

from .client import (Client, GranflowError, Job, JobState, Snapshot, SnapshotAssembler, Stop,
                     TimeStepSuggestion)
from .results import Result, load

__all__ = ["Client", "GranflowError", "Job", "JobState", "Result", "Snapshot",
           "SnapshotAssembler", "Stop", "TimeStepSuggestion", "load"]
