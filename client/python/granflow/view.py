"""granflow-view: a live view of a granflow server's jobs in the browser.

    granflow-view [--server HOST:PORT] [--listen 127.0.0.1:8080] [client settings]

serves, on loopback by default, a page (view_static/: no page or script from
anywhere else) with the server's jobs (state, progress, time left, speed) and,
for the job picked, its streamed snapshot fields drawn as heat maps as they
arrive (field picker, colour scale, the channel's walls, plate, slot and
inserts over them), the health figures (largest overlap, kinetic energy per
grain) as small time series, and a finished job's download link. A server
that goes away is said in the page, and the page goes on when it is back.

The page talks to this process only (JSON and server-sent events); this
process talks to the granflow server with granflow.Client.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import math
import os
import pathlib
import shutil
import tempfile
import threading
from typing import Any, Dict, Optional

import grpc
import numpy as np
from aiohttp import web

from .client import (DEFAULT_SERVER, Client, GranflowError, Job, JobState, SnapshotAssembler,
                     Stop, _loopback)

STATIC = pathlib.Path(__file__).with_name("view_static")
# A job id as the server makes them (and at most what it accepts).
_MAX_ID = 64


def _finite(x: float) -> Optional[float]:
    return x if math.isfinite(x) else None


def job_json(info) -> Dict[str, Any]:
    p = info.progress
    return {
        "id": info.id, "state": JobState(info.state).name, "label": info.label,
        "scene_name": info.scene_name, "grains": info.grains, "error": info.error,
        "created": info.created, "result_bytes": info.result_bytes,
        # JSON has no NaN or infinity: a run gone bad sends null for them.
        "progress": {
            "phase": p.phase, "time": _finite(p.time), "end_time": _finite(p.end_time),
            "eta_seconds": _finite(p.eta_seconds), "speed": _finite(p.particle_steps_per_second),
            "max_overlap_ratio": _finite(p.max_overlap_ratio),
            "kinetic_per_grain": _finite(p.kinetic_per_grain),
            "discharged": p.discharged, "step": p.step,
        } if info.HasField("progress") else None,
    }


def geometry(scene: Dict[str, Any]) -> Optional[Dict[str, Any]]:
    """What the page draws over the maps: the channel's walls (x = 0, 2W),
    its plate at y = 0 with the slot, and the inserts' cross-sections. The
    server gives the job's scene with every number field (GetJob with_scene
    fills in the engine's defaults), so none is assumed here."""
    c = scene.get("channel")
    if not c:
        return None
    width = float(c["width"])
    return {"width": width, "height": float(c["height"]),
            "slot_width": float(c["slot_width"]),
            "slot_centre": 0.5 * width,
            "inserts": [{"x": float(i["x"]), "height": float(i["height"]),
                         "diameter": float(i["diameter"])}
                        for i in c.get("inserts", [])]}


def snapshot_json(snap) -> Dict[str, Any]:
    """A whole snapshot for the page: each field as little-endian float32 in
    base64 (NaN for empty bins), rows y outer."""
    return {"frame": snap.frame, "time": snap.time, "nx": len(snap.x_edges) - 1,
            "ny": len(snap.y_edges) - 1, "x_edges": snap.x_edges.tolist(),
            "y_edges": snap.y_edges.tolist(),
            "fields": {name: {"unit": snap.units.get(name, ""),
                              "data": base64.b64encode(
                                  np.ascontiguousarray(v, dtype="<f4").tobytes()).decode()}
                       for name, v in snap.fields.items()}}


class View:
    def __init__(self, server: Optional[str], timeout: float, client_options: Dict[str, Any]):
        self.server = server or os.environ.get("GRANFLOW_SERVER") or DEFAULT_SERVER
        self.timeout = timeout
        self.client_options = client_options
        self._client: Optional[Client] = None
        self._lock = threading.Lock()
        self.hosts: set = set()  # host:port the page may name (serve() fills it)

    def client(self) -> Client:
        """The connection: made at the first call that reaches the server, then
        kept (its channel reconnects by itself after a loss, and the watches
        in flight go on on it)."""
        with self._lock:
            if self._client is None:
                self._client = Client(self.server, timeout=self.timeout, **self.client_options)
            return self._client

    def call(self, fn):
        return fn(self.client())


def error_response(e: GranflowError) -> web.Response:
    status = {grpc.StatusCode.NOT_FOUND: 404, grpc.StatusCode.INVALID_ARGUMENT: 400,
              grpc.StatusCode.UNAUTHENTICATED: 401, grpc.StatusCode.PERMISSION_DENIED: 403,
              grpc.StatusCode.FAILED_PRECONDITION: 409}.get(e.code, 502)
    return web.json_response({"error": e.message, "code": e.code.name if e.code else None},
                             status=status)


def checked_id(request: web.Request) -> str:
    job_id = request.match_info["id"]
    if not job_id or len(job_id) > _MAX_ID or not (job_id.isascii() and job_id.isalnum()):
        raise web.HTTPBadRequest(text=json.dumps({"error": "id: not a job id"}),
                                 content_type="application/json")
    return job_id


def make_app(view: View) -> web.Application:
    routes = web.RouteTableDef()

    @routes.get("/")
    async def index(_):
        return web.FileResponse(STATIC / "index.html")

    @routes.get("/api/jobs")
    async def jobs(_):
        try:
            listed = await asyncio.to_thread(view.call, lambda c: c.list_jobs(limit=200))
        except GranflowError as e:
            return error_response(e)
        return web.json_response({"server": view.server, "jobs": [job_json(j.info) for j in listed]})

    @routes.get("/api/jobs/{id}")
    async def job(request):
        job_id = checked_id(request)
        try:
            j = await asyncio.to_thread(view.call, lambda c: c.job(job_id))
            scene = await asyncio.to_thread(view.call, lambda c: Job(c, j.info).scene())
        except GranflowError as e:
            return error_response(e)
        return web.json_response({"job": job_json(j.info), "geometry": geometry(scene)})

    @routes.get("/api/jobs/{id}/events")
    async def events(request):
        """Server-sent events: job, progress, snapshot (whole), connection, problem, end."""
        job_id = checked_id(request)
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-cache"})
        await response.prepare(request)
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue = asyncio.Queue()
        stop = Stop()  # the page went away: the watch ends at once
        # Snapshots a slow page has not taken yet: a newer one replaces them
        # (the page draws the latest), so the queue holds at most one.
        latest: Dict[str, Any] = {}

        def enqueue(kind: str, data: Any) -> None:
            if kind == "snapshot":
                fresh = "snapshot" not in latest
                latest["snapshot"] = data
                if not fresh:
                    return
                data = None  # taken from `latest` when its turn comes
            queue.put_nowait((kind, data))

        def put(kind: str, data: Any) -> None:
            if not stop.is_set():
                loop.call_soon_threadsafe(enqueue, kind, data)

        def watch() -> None:
            assembler = SnapshotAssembler()
            try:
                job = view.call(lambda c: Job(c, c.job(job_id).info))
                put("job", job_json(job.info))
                for event in job.events(lambda ok, msg: put("connection", {"connected": ok,
                                                                           "message": msg}),
                                        stop):
                    if stop.is_set():
                        return
                    kind = event.WhichOneof("event")
                    if kind == "job":
                        put("job", job_json(event.job))
                    elif kind == "progress":
                        info = job.info
                        info.progress.CopyFrom(event.progress)
                        put("progress", job_json(info)["progress"])
                    elif kind == "snapshot":
                        snap = assembler.feed(event.snapshot)
                        if snap is not None:
                            put("snapshot", snapshot_json(snap))
                        elif assembler.last_problem:
                            put("problem", {"message": assembler.last_problem})
                            assembler.last_problem = ""
                put("end", {"state": JobState(job.refresh().info.state).name})
            except GranflowError as e:
                put("problem", {"message": e.message, "code": e.code.name if e.code else None})
                put("end", {})
            except Exception as e:  # never a traceback as the page's only word
                put("problem", {"message": f"{type(e).__name__}: {e}"})
                put("end", {})

        thread = threading.Thread(target=watch, daemon=True)
        thread.start()
        try:
            while True:
                try:
                    kind, data = await asyncio.wait_for(queue.get(), timeout=15)
                except asyncio.TimeoutError:
                    await response.write(b": keepalive\n\n")
                    continue
                if kind == "snapshot":
                    data = latest.pop("snapshot")
                await response.write(f"event: {kind}\ndata: {json.dumps(data)}\n\n".encode())
                if kind == "end":
                    break
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            stop.set()  # cancels the watch in flight: its thread ends
        return response

    @routes.get("/api/jobs/{id}/result")
    async def result(request):
        """The job's result.h5, fetched (its SHA-256 checked) into a temporary
        directory, sent, and removed whatever happens."""
        job_id = checked_id(request)
        directory = tempfile.mkdtemp(prefix="granflow-view-")
        try:
            path = pathlib.Path(directory) / f"{job_id}.h5"
            try:
                await asyncio.to_thread(view.call, lambda c: Job(c, c.job(job_id).info).fetch(path))
            except GranflowError as e:
                return error_response(e)
            response = web.StreamResponse(headers={
                "Content-Type": "application/x-hdf5",
                "Content-Length": str(path.stat().st_size),
                "Content-Disposition": f'attachment; filename="{job_id}.h5"'})
            await response.prepare(request)
            with open(path, "rb") as f:
                while chunk := f.read(1 << 20):
                    await response.write(chunk)
            await response.write_eof()
            return response
        finally:
            shutil.rmtree(directory, ignore_errors=True)

    # Only pages of this view may ask it: the Host must be the address it
    # serves (no DNS rebinding), and nothing is done for another site's page.
    @web.middleware
    async def same_host(request, handler):
        if request.host not in view.hosts:
            return web.json_response({"error": f"Host {request.host!r} is not this view's "
                                               f"({', '.join(sorted(view.hosts))})"}, status=403)
        origin = request.headers.get("Origin")
        if origin is not None and origin.split("//", 1)[-1] not in view.hosts:
            return web.json_response({"error": f"Origin {origin!r} is not this view"}, status=403)
        return await handler(request)

    app = web.Application(middlewares=[same_host])
    app.add_routes(routes)
    app.router.add_static("/static/", STATIC, show_index=False, follow_symlinks=False)
    return app


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="granflow-view", description=__doc__.split("\n\n")[0])
    ap.add_argument("--server", help="the granflow server, HOST:PORT "
                    "(default $GRANFLOW_SERVER, else 127.0.0.1:50051)")
    ap.add_argument("--listen", default="127.0.0.1:8080",
                    help="where to serve the page, HOST:PORT (default 127.0.0.1:8080; port 0: any)")
    ap.add_argument("--port-file", help="write the bound port here once serving")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per call to the server")
    ap.add_argument("--tls-ca"), ap.add_argument("--tls-cert"), ap.add_argument("--tls-key")
    ap.add_argument("--token-file")
    args = ap.parse_args(argv)
    host, _, port = args.listen.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    if not _loopback(f"{host}:0"):
        ap.error(f"--listen {args.listen}: granflow-view serves loopback only (it has no login "
                 "of its own and calls the server with your token); reach it through ssh -L")
    options = {k: v for k, v in (("tls_ca", args.tls_ca), ("tls_cert", args.tls_cert),
                                 ("tls_key", args.tls_key), ("token_file", args.token_file)) if v}
    view = View(args.server, args.timeout, options)

    async def serve():
        runner = web.AppRunner(make_app(view))
        await runner.setup()
        site = web.TCPSite(runner, host, int(port))
        await site.start()
        bound = runner.addresses[0][1]
        view.hosts = {f"{h}:{bound}" for h in ("127.0.0.1", "localhost", "[::1]", host)}
        print(f"granflow-view on http://{host}:{bound}/ (server {view.server})", flush=True)
        if args.port_file:
            pathlib.Path(args.port_file).write_text(str(bound))
        await asyncio.Event().wait()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
