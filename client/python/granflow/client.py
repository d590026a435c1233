"""The client: a connection to a granflow server and the jobs on it.

The settings are the C++ client's (docs/client.md): the server from
$GRANFLOW_SERVER (else 127.0.0.1:50051), TLS from $GRANFLOW_TLS_CA,
$GRANFLOW_CLIENT_CERT and $GRANFLOW_CLIENT_KEY, the token from
$GRANFLOW_CLIENT_TOKEN_FILE or $GRANFLOW_TOKEN (sent as ``authorization:
Bearer ...``, never in plaintext beyond loopback). The server's own
GRANFLOW_TLS_CERT, GRANFLOW_TLS_KEY and GRANFLOW_TOKEN_FILE are not read.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import ipaddress
import os
import pathlib
import tempfile
import threading
import time
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Union

import grpc
from google.protobuf import json_format

from granflow.v1 import scene_pb2, service_pb2, service_pb2_grpc

from .errors import GranflowError, _read
from .messages import _add_settings, _inserts_message, _scene_message
from .snapshots import Snapshot, SnapshotAssembler

DEFAULT_SERVER = "127.0.0.1:50051"
# Keepalive pings on an idle stream (a queued job's watch can be quiet for
# minutes); servers refuse pings more often than every 5 minutes without data.
_KEEPALIVE_MS = 6 * 60 * 1000
# Results and snapshots are larger than gRPC's default 4 MiB receive limit allows.
_MAX_MESSAGE = 64 * 1024 * 1024
class JobState(enum.IntEnum):
    QUEUED = service_pb2.QUEUED
    RUNNING = service_pb2.RUNNING
    SUCCEEDED = service_pb2.SUCCEEDED
    FAILED = service_pb2.FAILED
    CANCELLED = service_pb2.CANCELLED

    @property
    def finished(self) -> bool:
        return self in (JobState.SUCCEEDED, JobState.FAILED, JobState.CANCELLED)


@dataclasses.dataclass
class TimeStepSuggestion:
    """SuggestTimeStep's answer (docs/server.md)."""

    time_step: float
    fraction: float
    predicted_error: float
    stability_time_scale: float
    stiffest_pair: str
    guard_time_step_max: float
    limited_by_guard: bool
    limited_by_range: bool
    definition: str


def _loopback(target: str) -> bool:
    """Whether a target reaches only this machine (a token may go there in plaintext)."""
    if target.startswith("unix:"):
        return True
    if ":///" in target:
        target = target.split(":///", 1)[1]
    host = target.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback  # not a name like 127.example.org
    except ValueError:
        return False


class Stop:
    """Ends a watch (Job.events(stop=...)) from another thread: set() cancels
    the call in flight, and the events end without an error."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.call = None

    def is_set(self) -> bool:
        return self._event.is_set()

    def set(self) -> None:
        self._event.set()
        call = self.call
        if call is not None:
            call.cancel()


class Client:
    """A connection to a granflow server.

    server: HOST:PORT (default $GRANFLOW_SERVER, else 127.0.0.1:50051);
    timeout: seconds to reach the server and for each unary call;
    tls_ca / tls_cert / tls_key: PEM files (TLS; a client certificate);
    token / token_file: the account's token (docs/server.md, "Identity").
    Raises GranflowError (UNAVAILABLE) when the server is not reached in time.
    """

    def __init__(self, server: Optional[str] = None, timeout: float = 30.0, *,
                 tls_ca: Optional[str] = None, tls_cert: Optional[str] = None,
                 tls_key: Optional[str] = None, token: Optional[str] = None,
                 token_file: Optional[str] = None, reconnect_timeout: float = 120.0):
        env = os.environ
        self.server = server or env.get("GRANFLOW_SERVER") or DEFAULT_SERVER
        self.timeout = float(timeout)
        self.reconnect_timeout = float(reconnect_timeout)
        tls_ca = tls_ca or env.get("GRANFLOW_TLS_CA")
        tls_cert = tls_cert or env.get("GRANFLOW_CLIENT_CERT")
        tls_key = tls_key or env.get("GRANFLOW_CLIENT_KEY")
        if bool(tls_cert) != bool(tls_key):
            raise GranflowError("tls_cert and tls_key go together", field="tls_cert")
        token_file = token_file or env.get("GRANFLOW_CLIENT_TOKEN_FILE")
        if token_file:
            lines = _read(token_file, "token_file").decode(errors="replace").splitlines()
            token = lines[0] if lines else ""
        token = (token if token is not None else env.get("GRANFLOW_TOKEN", "")).strip()
        tls = bool(tls_ca or tls_cert)
        if token and not tls and not _loopback(self.server):
            raise GranflowError(f"refusing to send a token in plaintext to {self.server}: "
                                "connect with TLS (tls_ca or GRANFLOW_TLS_CA)", field="token")
        self._metadata = (("authorization", "Bearer " + token),) if token else ()
        options = [("grpc.keepalive_time_ms", _KEEPALIVE_MS),
                   ("grpc.max_receive_message_length", _MAX_MESSAGE)]
        if tls:
            creds = grpc.ssl_channel_credentials(
                root_certificates=_read(tls_ca, "tls_ca") if tls_ca else None,
                private_key=_read(tls_key, "tls_key") if tls_key else None,
                certificate_chain=_read(tls_cert, "tls_cert") if tls_cert else None)
            self._channel = grpc.secure_channel(self.server, creds, options)
        else:
            self._channel = grpc.insecure_channel(self.server, options)
        try:
            grpc.channel_ready_future(self._channel).result(timeout=self.timeout)
        except grpc.FutureTimeoutError:
            self._channel.close()
            raise GranflowError(f"cannot reach the server at {self.server} within "
                                f"{self.timeout:g} s (server, timeout)",
                                grpc.StatusCode.UNAVAILABLE) from None
        self._stub = service_pb2_grpc.GranflowStub(self._channel)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method: str, request, timeout: Optional[float] = None):
        try:
            return getattr(self._stub, method)(request, timeout=timeout or self.timeout,
                                               metadata=self._metadata)
        except grpc.RpcError as e:
            raise GranflowError.from_rpc(e) from None

    # -- jobs ---------------------------------------------------------------

    def submit(self, scene: Union[Mapping[str, Any], str, os.PathLike, scene_pb2.Scene, None] = None,
               *, preset: Optional[str] = None, depth: Optional[float] = None,
               duration: Optional[float] = None, output_interval: Optional[float] = None,
               seed: Optional[int] = None, inserts: Optional[Any] = None,
               request_id: str = "", snapshot_fields: Sequence[str] = (), label: str = "",
               threads: Optional[int] = None, bin_size: Optional[float] = None,
               average_window: Optional[float] = None,
               settings: Optional[Mapping[str, Any]] = None,
               ranks: Optional[int] = None) -> "Job":
        """Submits a scene (a dict as the scene JSON, the path of a scene file, or
        a granflow.v1.Scene) or a preset with overrides (depth, duration,
        output_interval, seed, inserts: a list of {"x", "height", "diameter"}
        sharing one diameter and height, or {"count", "diameter", "height", "x"};
        [] for none). settings: scene fields by their path, set on the scene
        (a preset's once made), e.g. {"contacts.default_law.linear.mu": 0.3,
        "channel.inserts[1].height": 30}. ranks: MPI ranks the flow is split
        over (at most the server's --max-ranks-per-job). A request_id already
        seen returns that job. The server checks everything and refuses with the field
        named (GranflowError)."""
        request = service_pb2.SubmitJobRequest(request_id=request_id, label=label)
        request.snapshot_fields.extend(snapshot_fields)
        _add_settings(request, settings)
        if (scene is None) == (preset is None):
            raise GranflowError("give either a scene or a preset", field="scene")
        if scene is not None:
            if any(v is not None for v in (depth, duration, output_interval, seed, inserts)):
                raise GranflowError("depth, duration, output_interval, seed and inserts "
                                    "override a preset; a scene says them itself", field="scene")
            request.scene.CopyFrom(_scene_message(scene))
        else:
            p = request.preset
            p.name = preset
            for name, value in (("depth", depth), ("duration", duration),
                                ("output_interval", output_interval), ("seed", seed)):
                if value is not None:
                    setattr(p, name, value)
            if inserts is not None:
                p.inserts.CopyFrom(_inserts_message(inserts))
        if bin_size is not None:
            request.measure.bin_size = bin_size
        if average_window is not None:
            request.measure.average_window = average_window
        if threads is not None:
            request.threads = threads
        if ranks is not None:
            request.ranks = ranks
        return Job(self, self._call("SubmitJob", request))

    def job(self, job_id: str, with_scene: bool = False) -> "Job":
        """The job with this id (NOT_FOUND if there is none, or it is another
        user's); with_scene: its resolved scene too, in job.info.scene."""
        return Job(self, self._call("GetJob", service_pb2.GetJobRequest(id=job_id,
                                                                        with_scene=with_scene)))

    def list_jobs(self, states: Sequence[Union[JobState, int]] = (), request_id_prefix: str = "",
                  limit: Optional[int] = None) -> List["Job"]:
        """The jobs, newest first (those in `states`, with a request id starting
        with the prefix), every page up to `limit`."""
        out: List[Job] = []
        token = ""
        while True:
            r = self._call("ListJobs", service_pb2.ListJobsRequest(
                states=[int(s) for s in states],
                page_size=min(limit, 1000) if limit is not None else 1000, page_token=token,
                request_id_prefix=request_id_prefix))
            out.extend(Job(self, j) for j in r.jobs)
            token = r.next_page_token
            if not token or (limit is not None and len(out) >= limit):
                return out[:limit] if limit is not None else out

    def cancel(self, job_id: str) -> "Job":
        return Job(self, self._call("CancelJob", service_pb2.CancelJobRequest(id=job_id)))

    def suggest_time_step(self, quantity: str, accuracy: float,
                          scene: Union[Mapping[str, Any], str, os.PathLike, None] = None, *,
                          preset: Optional[str] = None, depth: Optional[float] = None,
                          settings: Optional[Mapping[str, Any]] = None) -> TimeStepSuggestion:
        """The largest time step whose predicted error in `quantity`
        ("restitution", "contact_duration", "discharge_rate", "exit_difference",
        "solids_fraction", "uy_profile") stays within `accuracy` (settings: as
        submit's)."""
        request = service_pb2.SuggestTimeStepRequest(quantity=quantity, accuracy=accuracy)
        _add_settings(request, settings)
        if (scene is None) == (preset is None):
            raise GranflowError("give either a scene or a preset", field="scene")
        if scene is not None:
            request.scene.CopyFrom(_scene_message(scene))
        else:
            request.preset.name = preset
            if depth is not None:
                request.preset.depth = depth
        r = self._call("SuggestTimeStep", request)
        return TimeStepSuggestion(r.time_step, r.fraction, r.predicted_error,
                                  r.stability_time_scale, r.stiffest_pair, r.guard_time_step_max,
                                  r.limited_by_guard, r.limited_by_range, r.definition)

    # -- streams ------------------------------------------------------------

    def _events(self, job_id: str, on_connection=None, stop=None) -> Iterator[Any]:
        """The job's events until its stream ends, resuming after a broken
        stream where it left off (from_sequence) for up to reconnect_timeout;
        on_connection(connected, message) hears of each loss and return.
        stop (a Stop) ends the watch from another thread, at once."""
        next_sequence = 0
        lost_since: Optional[float] = None
        while True:
            if stop is not None and stop.is_set():
                return
            call = self._stub.WatchJob(
                service_pb2.WatchJobRequest(id=job_id, from_sequence=next_sequence),
                metadata=self._metadata)
            if stop is not None:
                stop.call = call
                if stop.is_set():  # set between the check above and here: its cancel missed
                    call.cancel()
            try:
                for event in call:
                    if lost_since is not None and on_connection:
                        on_connection(True, f"the server at {self.server} is back")
                    lost_since = None
                    next_sequence = event.sequence + 1
                    yield event
                return
            except grpc.RpcError as e:
                if stop is not None and stop.is_set():
                    return
                # UNAVAILABLE: the server went away or is starting; CANCELLED
                # (not by a stop): a call that came in while the server was
                # shutting down.
                if e.code() not in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED):
                    raise GranflowError.from_rpc(e) from None
                now = time.monotonic()
                if lost_since is None and on_connection:
                    on_connection(False, f"lost the server at {self.server}: {e.details()}; "
                                         "reconnecting")
                lost_since = lost_since or now
                if now - lost_since > self.reconnect_timeout:
                    raise GranflowError(f"lost the server at {self.server} for "
                                        f"{self.reconnect_timeout:g} s while watching {job_id}",
                                        grpc.StatusCode.UNAVAILABLE) from None
                time.sleep(min(2.0, 0.2 + now - lost_since))
            finally:
                call.cancel()

    def _download(self, job_id: str, file: str, path: pathlib.Path,
                  frame_fields: Sequence[str] = (), partial: bool = False) -> str:
        """Streams one file of a job's result into `path` (via a temporary file
        beside it); returns its SHA-256, checked against the server's."""
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".part", dir=path.parent)
        digest = hashlib.sha256()
        expected = ""
        written = 0
        try:
            with os.fdopen(fd, "wb") as out:
                try:
                    for chunk in self._stub.FetchResult(
                            service_pb2.FetchResultRequest(id=job_id, file=file,
                                                           frame_fields=frame_fields,
                                                           partial=partial),
                            metadata=self._metadata):
                        if chunk.offset != written:
                            raise GranflowError(f"chunk at offset {chunk.offset}, expected "
                                                f"{written}", grpc.StatusCode.DATA_LOSS)
                        out.write(chunk.data)
                        digest.update(chunk.data)
                        written += len(chunk.data)
                        if chunk.last:
                            expected = chunk.sha256
                except grpc.RpcError as e:
                    raise GranflowError.from_rpc(e) from None
            if not expected:
                raise GranflowError(f"the download of {job_id} ended without its last chunk",
                                    grpc.StatusCode.DATA_LOSS)
            if digest.hexdigest() != expected:
                raise GranflowError(f"{path}: SHA-256 {digest.hexdigest()} differs from the "
                                    f"server's {expected}", grpc.StatusCode.DATA_LOSS)
            os.replace(tmp, path)
            return expected
        except BaseException:
            pathlib.Path(tmp).unlink(missing_ok=True)
            raise


class Job:
    """A job on the server. `info` is its latest granflow.v1.Job message."""

    def __init__(self, client: Client, info) -> None:
        self.client = client
        self.info = info

    def __repr__(self) -> str:
        return f"<granflow.Job {self.id} {JobState(self.info.state).name} {self.info.label!r}>"

    @property
    def id(self) -> str:
        return self.info.id

    def refresh(self) -> "Job":
        self.info = self.client._call("GetJob", service_pb2.GetJobRequest(id=self.id))
        return self

    @property
    def state(self) -> JobState:
        """The state now (asks the server)."""
        return JobState(self.refresh().info.state)

    @property
    def progress(self):
        return self.info.progress

    def cancel(self) -> "Job":
        self.info = self.client.cancel(self.id).info
        return self

    def scene(self) -> Dict[str, Any]:
        """The job's resolved scene (what the engine runs) as the scene JSON's dict."""
        info = self.client._call("GetJob", service_pb2.GetJobRequest(id=self.id, with_scene=True))
        return json_format.MessageToDict(info.scene, preserving_proto_field_name=True)

    def events(self, on_connection=None, stop: Optional[Stop] = None) -> Iterator[Any]:
        """The job's events (granflow.v1.JobEvent) until it ends, across a
        server restart (on_connection(connected, message) hears of it); a
        Stop ends them from another thread."""
        for event in self.client._events(self.id, on_connection, stop):
            if event.WhichOneof("event") == "job":
                self.info = event.job
            yield event

    def snapshots(self) -> Iterator[Snapshot]:
        """The snapshots of the fields asked for at submit, each whole, as they
        come, until the job ends."""
        assembler = SnapshotAssembler()
        for event in self.events():
            if event.WhichOneof("event") == "snapshot":
                snap = assembler.feed(event.snapshot)
                if snap is not None:
                    yield snap

    def wait(self, progress: bool = False, check: bool = True) -> JobState:
        """Waits until the job ends; progress=True draws a bar (tqdm: in a
        terminal and in Jupyter) over the flow's simulated time. Returns the
        final state; with check, raises GranflowError when it failed or was
        cancelled (its `message` the job's error)."""
        bar = None
        try:
            for event in self.events():
                kind = event.WhichOneof("event")
                if progress and kind == "progress":
                    p = event.progress
                    if bar is None:
                        from tqdm.auto import tqdm
                        bar = tqdm(total=1.0, unit="run", bar_format=(
                            "{l_bar}{bar}| {postfix}"), desc=self.id)
                    done = p.time / p.end_time if p.end_time > 0 else 0.0
                    bar.n = min(max(done, 0.0), 1.0)
                    eta = f", {p.eta_seconds:.0f} s left" if p.eta_seconds >= 0 else ""
                    bar.set_postfix_str(f"{p.phase} t {p.time:.4g}/{p.end_time:.4g}{eta}, "
                                        f"{p.particle_steps_per_second:.3g} p-s/s", refresh=True)
        finally:
            if bar is not None:
                bar.close()
        state = JobState(self.refresh().info.state)
        if not state.finished:  # the stream ended early: ask until it has
            while not state.finished:
                time.sleep(1.0)
                state = self.state
        if check and state != JobState.SUCCEEDED:
            raise GranflowError(f"job {self.id} {state.name}: {self.info.error}",
                                grpc.StatusCode.FAILED_PRECONDITION)
        return state

    def fetch(self, path: Union[str, os.PathLike], file: str = "h5",
              frame_fields: Optional[Sequence[str]] = None,
              partial: bool = False) -> pathlib.Path:
        """Downloads the result ("h5"; "summary": without the particle frames;
        "xdmf", "average.xdmf": the ParaView sidecars) to `path`, its SHA-256
        checked against the server's (and, for "h5", the job's record). A
        summary with `frame_fields` keeps only those binned fields per frame
        (every field's window averages stay). With `partial` (file "summary"
        only), a job not yet succeeded gives its summary as far as it got, as
        of its last checkpoint of the flow (FAILED_PRECONDITION before one)."""
        path = pathlib.Path(path)
        if isinstance(frame_fields, str):
            raise GranflowError("frame_fields: a list of field names, not one string",
                                field="frame_fields")
        sha = self.client._download(self.id, "" if file == "h5" else file, path,
                                    list(frame_fields or ()), partial)
        if file == "h5" and self.refresh().info.result_sha256 not in ("", sha):
            path.unlink(missing_ok=True)
            raise GranflowError(f"{path}: SHA-256 {sha} differs from the job's record "
                                f"{self.info.result_sha256}", grpc.StatusCode.DATA_LOSS)
        return path
