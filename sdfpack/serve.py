"""``sdfpack serve JOB``: the rehearsal as a local HTTP service for a cell controller.

The job file fixes the cell (container, camera and pick poses, object set, method); each
request brings the camera's latest frame(s) and, optionally, the buffer, and gets the plan
back as JSON (the same record as ``plan.json``). FastAPI serves it with its OpenAPI page at
``/docs``; it binds to 127.0.0.1 unless ``--allow-remote`` says otherwise. Requests are
capped in size and validated, and no path taken from a request is ever opened.

:class:`RehearsalService` is the same in-process (the Python API).
"""

from __future__ import annotations

import argparse
import base64
import binascii
import dataclasses
import threading
from collections.abc import Sequence
from typing import Literal

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from rich.console import Console

from objectlib.records import ProcessedObject
from planner.errors import PlannerError
from realcell.errors import JobError
from realcell.frames import check_depth_frame
from realcell.job import Job, load_job
from realcell.plan_dir import plan_record
from realcell.rehearse import RehearseOptions, SceneCache, rehearse
from sdfpack.hosts import check_host
from sdfpack.rehearse import job_objects

MAX_BODY_BYTES = 64 * 1024 * 1024
"""Largest request body accepted [bytes] (four 1280x720 float32 frames in base64 fit)."""


class FrameBody(BaseModel):
    """One depth image, laid out like ``sensor_msgs/Image``."""

    model_config = ConfigDict(extra="forbid")
    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    encoding: Literal["16UC1", "32FC1"]
    data: str = Field(description="base64 of the row-major pixels (little-endian)")


class PlanRequest(BaseModel):
    """A request for the next placement."""

    model_config = ConfigDict(extra="forbid")
    frames: list[FrameBody] = Field(min_length=1, max_length=8)
    buffer: list[str] | None = Field(default=None, min_length=1, max_length=10)
    rehearse: bool = True


class RehearsalService:
    """Plans and rehearses for one cell in-process: the job fixes the cell, each call brings
    new frames (and optionally the buffer)."""

    def __init__(self, job: Job, console: Console | None = None) -> None:
        """Loads the job's objects once (collision hulls from the cache)."""
        self.job = job
        self._objects: dict[str, ProcessedObject] = job_objects(job, console)
        self._lock = threading.Lock()  # one rehearsal at a time: 2 cores, one MuJoCo scene
        self._cache = SceneCache()  # the compiled scene, kept from request to request

    def plan(self, frames: Sequence[np.ndarray], buffer: Sequence[str] | None = None,
             rehearse_step: bool = True) -> dict:
        """The plan (``plan.json``'s record) for ``frames`` of the job's camera [m].

        Raises:
            JobError: bad frames or an unknown object.
        """
        job = self.job
        checked = tuple(job.camera.undistort_depth(
            check_depth_frame(np.asarray(f, dtype=np.float32), job.camera, f"frames.{k}"))
            for k, f in enumerate(frames))
        names = tuple(buffer) if buffer else job.buffer
        job = dataclasses.replace(job, frames=checked, frame_paths=(None,) * len(checked),
                                  buffer=names)
        missing = [n for n in names if n not in self._objects]
        with self._lock:
            if missing:
                self._objects.update(job_objects(job))
            plan = rehearse(job, self._objects, RehearseOptions(rehearse=rehearse_step),
                            self._cache)
        return plan_record(job, plan)


def decode_frame(frame: FrameBody, index: int, depth_scale: float) -> np.ndarray:
    """A request frame as ``float32[H, W]`` depth [m] (NaN where missing).

    Raises:
        JobError: bad base64 or a pixel count that does not match the size.
    """
    try:
        raw = base64.b64decode(frame.data, validate=True)
    except (binascii.Error, ValueError):
        raise JobError("request", f"frames.{index}.data", "not valid base64") from None
    dtype = np.dtype("<u2") if frame.encoding == "16UC1" else np.dtype("<f4")
    expected = frame.width * frame.height * dtype.itemsize
    if len(raw) != expected:
        raise JobError("request", f"frames.{index}.data", f"{len(raw)} bytes for a "
                       f"{frame.width}x{frame.height} {frame.encoding} image ({expected} needed)")
    pixels = np.frombuffer(raw, dtype=dtype).reshape(frame.height, frame.width)
    depth = pixels.astype(np.float32) * (depth_scale if frame.encoding == "16UC1" else 1.0)
    return np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)


def make_app(service: RehearsalService) -> FastAPI:
    """The FastAPI application of ``service``."""
    app = FastAPI(title="sdfpack rehearsal service",
                  description="Plans and rehearses the next placement of a real packing cell "
                              "from its depth frames.")

    @app.middleware("http")
    async def cap_body(request: Request, call_next):
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY_BYTES):
            return JSONResponse({"error": f"request body over {MAX_BODY_BYTES} bytes"}, 413)
        if length is None and request.method == "POST":
            return JSONResponse({"error": "a Content-Length header is required"}, 411)
        return await call_next(request)

    @app.get("/health")
    def health() -> dict:
        """The service is up; the cell it plans for."""
        job = service.job
        return {"status": "ok", "job": job.source.name, "buffer": list(job.buffer),
                "camera": {"width": job.camera.width, "height": job.camera.height}}

    @app.post("/plan")
    def plan(body: PlanRequest) -> JSONResponse:
        """Plans and rehearses the next placement from the request's frames."""
        try:
            frames = [decode_frame(f, k, service.job.camera.depth_scale)
                      for k, f in enumerate(body.frames)]
            return JSONResponse(service.plan(frames, body.buffer, body.rehearse))
        except PlannerError as exc:
            return JSONResponse({"error": str(exc)}, 422)

    return app


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sdfpack serve``."""
    parser.add_argument("job", help="job file fixing the cell (its frames are not used)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default "
                        "127.0.0.1; another needs --allow-remote)")
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow binding to a non-loopback address")


def run_serve(args: argparse.Namespace, console: Console) -> int:
    """Runs ``sdfpack serve`` until interrupted."""
    import uvicorn

    check_host(args.host, args.allow_remote, console)
    if not 1 <= args.port <= 65535:
        raise JobError("--port", None, f"must be in 1-65535, got {args.port}")
    service = RehearsalService(load_job(args.job), console)
    console.print(f"serving {service.job.source.name} on http://{args.host}:{args.port} "
                  f"(OpenAPI page: /docs)")
    uvicorn.run(make_app(service), host=args.host, port=args.port, log_level="warning")
    return 0
