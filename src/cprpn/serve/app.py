"""The HTTP planning service: a FastAPI app factory (``create_app``) and the viewer's routes.

Why this shape: planning is CPU work, so every request that plans, decodes an upload or renders a
map runs in a thread pool sized to the cores, never on the event loop; a gate admits a bounded
number of such jobs and answers the rest with 503 + Retry-After, so an overloaded service stays
responsive (``/healthz`` answers at once) instead of queueing without bound. Every bad input is a
4xx with ``{"error": "..."}``; the planners' answers are the JSON ``cprpn plan --out`` writes.
"""
from __future__ import annotations

import asyncio
import base64
import io
import logging
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import asynccontextmanager
from importlib.resources import files as package_files
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from fastapi import FastAPI, File, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from cprpn.planning.base import strict_json  # the one JSON rule, as `cprpn plan --out`
from cprpn.errors import ConfigError, CprpnError, InvalidPointError, MapFormatError
from cprpn.maps.grid import ROBOT_RADIUS_M
from cprpn.maps.io import map_picture
from cprpn.planning.api import default_planner, plan_report
from cprpn.planning.problem import Problem
from cprpn.planning.registry import planner_names
from cprpn.planning.service import PlannerCache, Proposal, plan_with_proposal
from cprpn.planning.stop import time_limit
from cprpn.serve.limits import MAX_ROBOT_RADIUS_M, LimitExceeded, Limits
from cprpn.serve.store import MapStore, UnknownMap

log = logging.getLogger(__name__)

API_VERSION = "1"
WEB_DIR = Path(str(package_files("cprpn") / "web"))


class Busy(Exception):
    """The service is full or the request ran out of time: 503 with Retry-After."""


class PlanRequest(BaseModel):
    """One planning query (``POST /v1/plan``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={
        "examples": [{"map_id": "ros-lse_arena", "start": [10, 10], "goal": [60, 45],
                      "units": "px", "planner": "astar"}]})

    map_id: str = Field(min_length=1, max_length=200, description="an id from GET /v1/maps")
    start: tuple[float, float] = Field(description="(x, y): pixels (x = column, y = row) or metres")
    goal: tuple[float, float] = Field(description="(x, y), same units as start")
    units: Literal["px", "m"] = Field("px", description="px, or map metres (ROS origin convention)")
    robot_radius_m: float = Field(ROBOT_RADIUS_M, ge=0, le=MAX_ROBOT_RADIUS_M,
                                  description="obstacles are inflated by this radius")
    planner: Literal[tuple(planner_names())] | None = Field(  # type: ignore[valid-type]
        None, description="planner name; default: the learned planner when its weights ship")
    time_limit: float | None = Field(None, gt=0, description="seconds the planner may take, as "
                                     "`cprpn plan --time-limit` (default: the planner's own stop "
                                     "condition); at most the service's request timeout")
    layers: bool = Field(True, description="include the region and probability as PNG images")


class _Gate:
    """A counter of admitted jobs; thread-safe because jobs end on worker threads."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._used = 0
        self._lock = threading.Lock()

    def try_acquire(self) -> bool:
        with self._lock:
            if self._used >= self.size:
                return False
            self._used += 1
            return True

    def release(self, *_: object) -> None:
        with self._lock:
            self._used -= 1

    @property
    def in_use(self) -> int:
        return self._used


class PlanningService:
    """The state behind the routes: maps, planners, the worker pool and its gate."""

    def __init__(self, limits: Limits, maps_dir: Path | None) -> None:
        self.limits = limits
        self.store = MapStore(limits)
        self.shared_ids = self.store.add_shared(maps_dir)
        self.planners = PlannerCache()
        self.default_planner = default_planner()
        self._executor: ThreadPoolExecutor | None = None
        self._executor_lock = threading.Lock()
        self.gate = _Gate(limits.pending)

    def executor(self) -> ThreadPoolExecutor:
        """The worker pool, made on first use (and again after a lifespan shutdown: test
        clients run one lifespan per client)."""
        with self._executor_lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=self.limits.workers,
                                                    thread_name_prefix="cprpn-plan")
            return self._executor

    def shutdown(self) -> None:
        """Stop the worker pool: queued jobs are cancelled, running ones finish."""
        with self._executor_lock:
            ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=False, cancel_futures=True)

    async def offload(self, fn, *args):
        """Run ``fn(*args)`` on the worker pool within the request timeout; Busy when the gate is
        full or time runs out. The gate slot is held until the job really ends (a timed-out job
        still occupies its worker), so the bound is on work, not on waiting clients."""
        if not self.gate.try_acquire():
            raise Busy(f"the service is busy ({self.gate.size} requests in progress)")
        try:
            cf: Future = self.executor().submit(fn, *args)
        except RuntimeError:  # shutting down
            self.gate.release()
            raise Busy("the service is shutting down") from None
        cf.add_done_callback(self.gate.release)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(cf), self.limits.request_timeout_s)
        except asyncio.TimeoutError:
            cf.cancel()  # only succeeds while it still waits for a worker
            raise Busy(f"the request did not finish within {self.limits.request_timeout_s:g} s") \
                from None

    # ------------------------------------------------------------------ jobs (worker threads)
    def plan_job(self, req: PlanRequest) -> dict:
        name = req.planner or self.default_planner
        grid = self.store.inflated(req.map_id, req.robot_radius_m)
        start, goal = req.start, req.goal
        if req.units == "m":
            start, goal = (tuple(float(v) for v in grid.world_to_pixel(np.array(p))[0])
                           for p in (start, goal))
        problem = Problem(grid, start, goal)  # InvalidPointError -> 422
        planner = self.planners.get(name)
        stop = time_limit(req.time_limit) if req.time_limit is not None else None
        result, proposal = plan_with_proposal(planner, problem, stop)
        report = plan_report(grid, result, problem.start, problem.goal)
        report.update(map_id=req.map_id, robot_radius_m=req.robot_radius_m, units=req.units)
        report.update(_layers(proposal) if req.layers else {"region": None, "probability": None})
        return strict_json(report)

    def upload_job(self, files: list[tuple[str, bytes]]) -> dict:
        return self.store.add_upload(files).info()

    def image_job(self, map_id: str) -> bytes:
        return _png(map_picture(self.store.get(map_id).grid))

    def warm(self) -> None:
        """Build the default planner now (the learned one loads its network) so the first
        request does not pay for it."""
        self.planners.get(self.default_planner)


def _png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def _b64png(a: np.ndarray) -> str:
    return base64.b64encode(_png(a)).decode("ascii")


def _layers(p: Proposal) -> dict:
    """Region (255 inside) and probability (0..255) as base64 PNGs the viewer draws."""
    region = None if p.region is None else {
        "pixels": int(p.region.sum()), "png": _b64png(np.where(p.region, 255, 0).astype(np.uint8))}
    prob = None if p.probability is None else {
        "png": _b64png(np.clip(np.rint(p.probability * 255), 0, 255).astype(np.uint8))}
    return {"region": region, "probability": prob}


def _error(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status, headers=headers)


class BodyLimit:
    """Refuse request bodies over ``max_bytes`` with 413 before they are parsed or spooled:
    by Content-Length when given, else by counting the chunks as they arrive."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_big = f"request body over the limit of {self.max_bytes} bytes"
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await _error(400, "bad Content-Length header")(scope, receive, send)
                return
            if n > self.max_bytes:
                await _error(413, too_big)(scope, receive, send)
                return
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise StarletteHTTPException(413, too_big)
            return message

        await self.app(scope, counted, send)


def create_app(limits: Limits | None = None, maps_dir: str | Path | None = "shared",
               warm: bool = False) -> FastAPI:
    """The service. ``maps_dir``: "shared" preloads ``cprpn.bench.suites.default_maps_dir()``,
    a folder preloads that one, None preloads nothing. ``warm`` builds the default planner now."""
    limits = limits or Limits()
    if maps_dir == "shared":
        from cprpn.bench.suites import default_maps_dir
        maps_dir = default_maps_dir()
    svc = PlanningService(limits, Path(maps_dir) if maps_dir is not None else None)
    if warm:
        svc.warm()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        svc.shutdown()

    # no /docs or /redoc: FastAPI's pages load their scripts from a CDN; the schema is enough
    app = FastAPI(title="cprpn planning service", version=API_VERSION, lifespan=lifespan,
                  docs_url=None, redoc_url=None,
                  description="Plan robot paths with CP-RPN and the reference planners. Points "
                              "are (x, y) pixels (x = column, y = row) unless units = m.")
    app.state.service = svc
    app.add_middleware(BodyLimit, max_bytes=limits.max_upload_bytes)
    _install_error_handlers(app, limits)

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(WEB_DIR / "index.html", media_type="text/html")

    app.mount("/web", StaticFiles(directory=WEB_DIR), name="web")

    @app.get("/healthz", summary="liveness and load")
    async def healthz() -> dict:
        return {"status": "ok", "workers": limits.workers, "in_progress": svc.gate.in_use,
                "capacity": svc.gate.size, "maps": len(svc.store.list())}

    @app.get("/v1/planners", summary="planner names, the default and the request defaults")
    async def planners() -> dict:
        return {"planners": planner_names(), "default": svc.default_planner,
                "defaults": {"robot_radius_m": ROBOT_RADIUS_M, "time_limit": None, "units": "px"},
                "limits": {"max_upload_bytes": limits.max_upload_bytes,
                           "max_map_pixels": limits.max_map_pixels,
                           "request_timeout_s": limits.request_timeout_s}}

    @app.get("/v1/maps", summary="the maps this service plans on")
    async def list_maps() -> dict:
        return {"maps": svc.store.list()}

    @app.post("/v1/maps", status_code=201, summary="upload a map",
              description="One file (.png/.pgm/.jpg/.bmp image, Moving AI .map, .npy) or a ROS "
                          "map_server .yaml plus the image it names, as multipart 'files'.")
    async def upload_map(files: Annotated[list[UploadFile], File(description="the map file(s)")]
                         ) -> dict:
        data = [(f.filename or "", await f.read()) for f in files]
        return await svc.offload(svc.upload_job, data)

    @app.get("/v1/maps/{map_id}", summary="one map's size, resolution and origin")
    async def map_info(map_id: str) -> dict:
        return svc.store.get(map_id).info()

    @app.get("/v1/maps/{map_id}/image.png", summary="the map as a picture",
             response_class=Response,
             responses={200: {"content": {"image/png": {}}}})
    async def map_image(map_id: str) -> Response:
        svc.store.get(map_id)  # 404 before queueing
        png = await svc.offload(svc.image_job, map_id)
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=60"})

    @app.post("/v1/plan", summary="plan a path",
              description="The JSON `cprpn plan --out` writes (status, path in pixels and metres, "
                          "metrics, validation, per-stage timings), plus map_id, units, and the "
                          "planner's region and probability as base64 PNGs (null when it has "
                          "none). No path is status no_path with 200; bad input is a 4xx.")
    async def plan(req: PlanRequest) -> JSONResponse:
        if req.time_limit is not None and req.time_limit > limits.request_timeout_s:
            raise ConfigError(f"time_limit must be at most {limits.request_timeout_s:g} s")
        svc.store.get(req.map_id)  # 404 before queueing
        return JSONResponse(await svc.offload(svc.plan_job, req))

    return app


def _install_error_handlers(app: FastAPI, limits: Limits) -> None:
    """Every failure as ``{"error": "..."}`` with a 4xx (or 503 + Retry-After when busy)."""

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, str(exc.detail), getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = []
        for e in exc.errors()[:5]:
            loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            parts.append(f"{loc}: {e.get('msg', 'invalid')}" if loc else e.get("msg", "invalid"))
        return _error(422, "; ".join(parts) or "invalid request")

    @app.exception_handler(UnknownMap)
    async def unknown_map(request: Request, exc: UnknownMap) -> JSONResponse:
        return _error(404, f"no map with id {exc.args[0]!r} (see GET /v1/maps)")

    @app.exception_handler(InvalidPointError)
    async def bad_point(request: Request, exc: InvalidPointError) -> JSONResponse:
        return _error(422, str(exc))

    @app.exception_handler(LimitExceeded)
    async def too_large(request: Request, exc: LimitExceeded) -> JSONResponse:
        return _error(413, str(exc))

    @app.exception_handler(CprpnError)
    async def bad_input(request: Request, exc: CprpnError) -> JSONResponse:
        return _error(400 if isinstance(exc, (MapFormatError, ConfigError)) else 422, str(exc))

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        # a bug, not bad input: say so in the same JSON shape (the fuzz test fails on any 5xx)
        log.exception("internal error on %s %s", request.method, request.url.path)
        return _error(500, f"internal error: {type(exc).__name__}")

    @app.exception_handler(Busy)
    async def busy(request: Request, exc: Busy) -> JSONResponse:
        return _error(503, str(exc), {"Retry-After": str(limits.retry_after_s)})
