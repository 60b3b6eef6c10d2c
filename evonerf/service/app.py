"""The HTTP API of `evonerf serve`: sessions, frames, training, plans, outcomes, health, metrics and a page.

`Service` holds the sessions, reopens them from the state folder and trains them in one background thread;
`create_app(service)` is the FastAPI app over it. Every error a request can cause is a 4xx JSON body
`{"error": ..., "field": ...}` naming what is wrong, and changes nothing; the trainer never dies of a request.
"""

from __future__ import annotations

import base64
import io
import logging
import secrets
import shutil
import threading
import time
from collections import defaultdict, deque
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Literal

import cv2
import numpy as np
from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field

import configs
from configs import InputError
from evonerf.config import Config
from evonerf.service.session import RequestError, Session, UnknownGrasp, check_rigid, grasp_pose

__all__ = ["Service", "create_app", "SESSION_SECTIONS"]

log = logging.getLogger(__name__)

SESSION_SECTIONS = ("nerf", "evolve", "heightmap", "predict", "planner", "grasps", "declutter", "service")
"""config sections a session may override"""

GRIPPERS = {"yumi": None, "panda": "panda"}
"""gripper presets a session may name: the default YuMi-like hand, or a shipped preset layer"""


class ApiError(Exception):
    """An error response: HTTP `status`, the `field` at fault and a message."""

    def __init__(self, status: int, field: str, message: str) -> None:
        super().__init__(message)
        self.status, self.field = status, field


# -- request bodies -------------------------------------------------------------------------------
def _matrix(n: int):
    """An n×n matrix as the schema states it: n rows of n numbers (a ragged one is a 422 naming the field)."""
    return Annotated[list[Annotated[list[float], Field(min_length=n, max_length=n)]], Field(min_length=n, max_length=n)]


Matrix3, Matrix4 = _matrix(3), _matrix(4)


class CameraSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    K: Matrix3 = Field(description="3×3 intrinsics, pixels (OpenCV)")
    width: int = Field(gt=0, le=8192, description="image width, pixels")
    height: int = Field(gt=0, le=8192, description="image height, pixels")


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    camera: CameraSpec
    T_world_table: Matrix4 = Field(
        default_factory=lambda: np.eye(4).tolist(),
        description="4×4 pose of the table frame in the robot's world: origin on the table top at the workspace "
        "centre, z up",
    )
    gripper: Literal["yumi", "panda"] = "yumi"
    seed: int = Field(0, ge=0, lt=2**63, description="seed of the NeRF's initialisation and sampling")
    background_training: bool = Field(
        True, description="train between requests; false: only when POST .../train asks (a simulated clock)"
    )
    overrides: dict[str, dict] = Field(default_factory=dict, description="config values by section, as the YAML")


class FrameIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    image: str = Field(description="base64 of the image file (png, jpeg) or of a .npy array (H, W, 3)")
    encoding: Literal["png", "jpeg", "npy"]
    T_world_cam: Matrix4 = Field(description="4×4 camera-to-world pose, OpenCV axes")
    timestamp: float | None = Field(None, description="capture time, seconds")


class TrainIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    steps: int = Field(ge=0, le=100_000)


class OutcomeIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    grasp_id: str = Field(max_length=64)
    success: bool
    changed_boxes: list[tuple[list[float], list[float]]] | None = Field(
        None, description="world boxes [min xyz, max xyz] the robot knows changed; none: the service finds them"
    )


# -- the service ----------------------------------------------------------------------------------
class Service:
    """The sessions of one state folder, the Rad-Net they plan with, and the background trainer.

    Args:
        state_dir: where sessions live (`sessions/<id>/`, see `evonerf.service.session`).
        config: the root config a new session starts from (its preset and options).
        net: the Rad-Net every session plans with, exported once here for all of them (`RadNet.export`).
        token: when set, every request must carry it (`Authorization: Bearer ...` or `?token=`).
    """

    def __init__(self, state_dir: Path, config, net, token: str | None = None) -> None:
        self.state_dir, self.token = Path(state_dir), token
        self.net = net if net.exported else net.export()
        self.base = configs.to_dict(config)
        self.limits = config.service
        self.sessions: dict[str, Session] = {}
        self.broken: dict[str, str] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started = time.time()
        self.latency: dict[str, deque] = defaultdict(lambda: deque(maxlen=2000))
        (self.state_dir / "sessions").mkdir(parents=True, exist_ok=True)

    def open_sessions(self) -> None:
        """Reopen every session of the state folder (a folder that cannot be read is reported, not fatal)."""
        for folder in sorted((self.state_dir / "sessions").iterdir()):
            if not (folder / "session.json").is_file():
                continue
            try:
                self.sessions[folder.name] = Session.open(folder, self.net)
            except Exception as error:  # one damaged session must not keep the others down
                log.exception("session %s could not be reopened", folder.name)
                self.broken[folder.name] = f"{type(error).__name__}: {error}"

    def start(self) -> None:
        self._warm_up()
        self._thread = threading.Thread(target=self._train_forever, name="evonerf-trainer", daemon=True)
        self._thread.start()

    def _warm_up(self) -> None:
        """Plan once on a made-up heightmap, so the first robot's first plan does not wait for numba's compiler."""
        from evonerf.planners import RadNetPlanner
        from radnet.heightmap import HeightmapSpec

        config = configs.from_dict(Config, self.base)
        spec = HeightmapSpec.from_config(config.heightmap)
        heightmap = np.zeros(spec.shape, np.float32)
        c = spec.size_px // 2
        heightmap[c - 4 : c + 4, c - 4 : c + 4] = 0.08  # a tumbler-sized block
        planner = RadNetPlanner.from_config(self.net, config)
        planner.min_confidence = 0.0
        planner.plan(heightmap, spec)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        for session in list(self.sessions.values()):
            session.checkpoint(force=True)

    def _train_forever(self) -> None:
        while not self._stop.is_set():
            busy = False
            for session in list(self.sessions.values()):
                try:
                    busy |= session.background_step()
                    session.checkpoint()
                    session.error = None
                except Exception as error:  # a session's failure is reported in its status, the others go on
                    if session.error is None:
                        log.exception("session %s: background training failed", session.id)
                    session.error = f"{type(error).__name__}: {error}"
            if not busy:
                self._stop.wait(0.02)

    def create_session(self, body: SessionCreate) -> Session:
        with self._lock:  # the limit holds however many requests make sessions at once
            if len(self.sessions) >= self.limits.max_sessions:
                raise ApiError(429, "session", f"the service holds its limit of {self.limits.max_sessions} sessions")
            session = self._new_session(body)
            self.sessions[session.id] = session
        return session

    def _new_session(self, body: SessionCreate) -> Session:
        K = np.asarray(body.camera.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise RequestError("camera.K", "need a finite 3×3 matrix with positive focal lengths")
        T_world_table = check_rigid(body.T_world_table, "T_world_table")
        for section in body.overrides:
            if section not in SESSION_SECTIONS:
                raise RequestError(f"overrides.{section}", f"not a section a session sets; one of {SESSION_SECTIONS}")
        data = self.base
        if GRIPPERS[body.gripper] is not None:
            data = configs.merge(data, configs.load_preset(GRIPPERS[body.gripper]))
        try:
            resolved = configs.to_dict(configs.from_dict(Config, configs.merge(data, body.overrides)))
        except InputError as error:
            raise RequestError("overrides", str(error)) from None
        session_id = secrets.token_hex(6)
        record = dict(
            id=session_id,
            key=secrets.token_urlsafe(18),
            T_world_table=T_world_table.tolist(),
            camera=dict(K=K.tolist(), width=body.camera.width, height=body.camera.height),
            gripper=body.gripper,
            seed=body.seed,
            background_training=body.background_training,
            created=time.time(),
            config=resolved,
        )
        return Session.create(self.state_dir / "sessions" / session_id, record, self.net)

    def delete_session(self, session: Session) -> None:
        with self._lock, session.lock:
            self.sessions.pop(session.id, None)
        shutil.rmtree(session.folder, ignore_errors=True)


# -- encoding -------------------------------------------------------------------------------------
def decode_image(data: str, encoding: str) -> np.ndarray:
    """The image array of a frame's base64 body, or a RequestError naming `image`."""
    try:
        raw = base64.b64decode(data, validate=True)
    except ValueError:
        raise RequestError("image", "not valid base64") from None
    if encoding == "npy":
        try:
            return np.load(io.BytesIO(raw), allow_pickle=False)
        except (ValueError, OSError, EOFError):
            raise RequestError("image", "not a .npy array") from None
    image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise RequestError("image", f"cannot be decoded as {encoding}")
    if image.dtype == np.uint16:
        image = (image.astype(np.float32) / 65535.0).astype(np.float32)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise RequestError("image", f"need a colour image, got shape {image.shape}")
    return cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB)


def npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def plan_json(session: Session, plan) -> dict:
    """The plan as the robot reads it: grasps above `planner.min_confidence`, and the best one however low,
    each in its world frame and the table's."""

    def grasp_json(grasp_id: str, g) -> dict:
        return dict(
            id=grasp_id,
            confidence=float(g.confidence),
            width=float(g.width),
            T_world_grasp=grasp_pose(session.T_world_table, g).tolist(),
            table=dict(x=float(g.x), y=float(g.y), z=float(g.z), theta=float(g.theta)),
        )

    pairs = list(zip(plan.grasp_ids, plan.grasps))
    return dict(
        plan_id=plan.id,
        step=plan.step,
        frames_seen=plan.frames_seen,
        frame_events=session.frames_trained[: plan.frames_seen],
        grasps=[grasp_json(i, g) for i, g in pairs if g.confidence >= session.min_confidence],
        best=grasp_json(*pairs[0]) if pairs else None,
        may_stop=plan.may_stop,
        compute_s=round(plan.seconds, 4),
    )


def _percentiles(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0}
    p50, p99 = (round(1e3 * float(np.percentile(v, q)), 2) for q in (50, 99))
    return {"n": int(v.size), "p50_ms": p50, "p99_ms": p99}


# -- the app --------------------------------------------------------------------------------------
def session_of(session_id: str, request: Request) -> Session:
    """The session of the path, if the request holds its key (X-Session-Key, or ?key= for a browser)."""
    session = request.app.state.service.sessions.get(session_id)
    if session is None:
        raise ApiError(404, "session_id", f"no session '{session_id}'")
    key = request.headers.get("x-session-key") or request.query_params.get("key", "")
    if not secrets.compare_digest(key.encode(), session.key.encode()):
        raise ApiError(403, "X-Session-Key", "missing or wrong session key (returned when the session was made)")
    return session


SessionOf = Annotated[Session, Depends(session_of)]


def create_app(service: Service) -> FastAPI:
    """The FastAPI app of `service` (OpenAPI docs at /docs); the lifespan reopens sessions and trains them."""

    @asynccontextmanager
    async def lifespan(app):
        service.open_sessions()
        service.start()
        yield
        service.stop()

    app = FastAPI(
        title="evonerf",
        summary="Evo-NeRF + Rad-Net for a robot: post frames, read the plan, report the grasp",
        lifespan=lifespan,
    )
    app.state.service = service

    def error(status: int, field: str, message: str) -> JSONResponse:
        return JSONResponse({"error": message, "field": field}, status_code=status)

    @app.exception_handler(ApiError)
    async def _api_error(request, exc: ApiError):
        return error(exc.status, exc.field, str(exc))

    @app.exception_handler(RequestError)
    async def _request_error(request, exc: RequestError):
        return error(422, exc.field, str(exc))

    @app.exception_handler(InputError)
    async def _input_error(request, exc: InputError):
        return error(422, "body", str(exc))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request, exc: RequestValidationError):
        first = exc.errors()[0]
        where = [str(p) for p in first["loc"] if p != "body"]
        # the field is named as the schema names it (`camera.K`); the message says which element (`camera.K.0`)
        field = "body" if first["type"] == "json_invalid" else ".".join(p for p in where if not p.isdigit())
        field = field or "body"
        return error(422, field, f"{'.'.join(where) or field}: {first['msg']}")

    @app.exception_handler(Exception)
    async def _unexpected(request, exc: Exception):
        log.exception("request %s %s failed", request.method, request.url.path)
        return error(500, "server", f"internal error: {type(exc).__name__}")

    @app.middleware("http")
    async def _guard(request: Request, call_next):
        """Size limit and token before anything is read; latency of everything after."""
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > service.limits.max_upload_bytes):
            return error(413, "body", f"body larger than the service's limit of {service.limits.max_upload_bytes} B")
        if request.headers.get("transfer-encoding", "").lower() == "chunked":
            return error(411, "body", "send a Content-Length: chunked bodies are not accepted")
        if service.token is not None and not request.url.path.startswith(("/docs", "/openapi.json")):
            given = request.headers.get("authorization", "").removeprefix("Bearer ").strip()
            given = given or request.query_params.get("token", "")
            if not secrets.compare_digest(given.encode(), service.token.encode()):
                return error(401, "authorization", "missing or wrong token (Authorization: Bearer <token>)")
        start = time.perf_counter()
        response = await call_next(request)
        route = request.scope.get("route")
        service.latency[f"{request.method} {getattr(route, 'path', request.url.path)}"].append(
            time.perf_counter() - start
        )
        return response

    @app.get("/health")
    def health():
        """Alive, and what it holds."""
        return dict(
            status="ok",
            sessions=len(service.sessions),
            broken_sessions=sorted(service.broken),
            uptime_s=round(time.time() - service.started, 1),
        )

    @app.get("/metrics")
    def metrics():
        """Frames queued, training speed and request latency, over all sessions."""
        sessions = [s.status() for s in list(service.sessions.values())]
        steps = sum(s["step"] for s in sessions)
        seconds = sum(s["train_seconds"] for s in sessions)
        return dict(
            sessions=len(sessions),
            frames_received=sum(s["frames_received"] for s in sessions),
            frames_queued=sum(s["frames_queued"] for s in sessions),
            steps=steps,
            steps_per_s=round(steps / seconds, 3) if seconds else 0.0,
            latency={route: _percentiles(v) for route, v in sorted(service.latency.items())},
        )

    @app.post("/sessions", status_code=201)
    def create_session(body: SessionCreate):
        """A new session; keep its `session_key`: every request of the session needs it (X-Session-Key)."""
        session = service.create_session(body)
        return dict(session_id=session.id, session_key=session.key, **_session_json(session))

    @app.get("/sessions/{session_id}")
    def get_session(session: SessionOf):
        return _session_json(session)

    @app.delete("/sessions/{session_id}", status_code=204)
    def delete_session(session: SessionOf):
        service.delete_session(session)
        return Response(status_code=204)

    @app.post("/sessions/{session_id}/frames", status_code=202)
    def post_frame(body: FrameIn, session: SessionOf):
        """Keep a posed frame; acknowledged (202) means written to disk. The NeRF trains on it next."""
        image = decode_image(body.image, body.encoding)
        seq = session.add_frame(image, np.asarray(body.T_world_cam), body.timestamp)
        return dict(event=seq, frames_received=session.frames_received, frames_queued=len(session._queue))

    @app.post("/sessions/{session_id}/train")
    def train(body: TrainIn, session: SessionOf):
        """Take the queued frames and train `steps` steps now: for a robot on a simulated clock."""
        return dict(step=session.train(body.steps), frames_seen=session.trainer.n_frames)

    @app.get("/sessions/{session_id}/plan")
    def plan(session: SessionOf, fresh: Annotated[bool, Query(description="plan now on every frame received")] = False):
        """The best grasps and whether capture may stop; the latest background plan unless `fresh`."""
        return plan_json(session, session.current_plan(fresh))

    @app.get("/sessions/{session_id}/maps")
    def maps(session: SessionOf, heatmap: bool = False):
        """The latest plan's heightmap (and Rad-Net's heatmap) as an .npz: heightmap, heatmap, plan_id."""
        plan = session.current_plan(fresh=False)
        arrays = dict(heightmap=plan.heightmap, plan_id=np.int64(plan.id))
        if heatmap:
            arrays["heatmap"] = session.heatmap(plan)
        return Response(npz_bytes(**arrays), media_type="application/octet-stream")

    @app.post("/sessions/{session_id}/outcomes")
    def outcome(body: OutcomeIn, session: SessionOf):
        """Report an executed grasp; the service resets what changed in the NeRF."""
        try:
            return session.add_outcome(body.grasp_id, body.success, body.changed_boxes)
        except UnknownGrasp as exc:
            raise ApiError(422, exc.field, str(exc)) from None

    @app.get("/sessions/{session_id}/page", response_class=HTMLResponse)
    def page(request: Request, session: SessionOf):
        """A page a person can watch: heightmap, Rad-Net's heatmap and grasp, frames; refreshes itself."""
        from evonerf.service.page import page_html

        return page_html(session, request.url.query)

    @app.get("/sessions/{session_id}/view.png")
    def view(session: SessionOf):
        from evonerf.service.page import view_png

        return Response(view_png(session), media_type="image/png")

    return app


def _session_json(session: Session) -> dict:
    c = session.config
    half = c.nerf.workspace_half_m
    box = [[-half, -half, 0.0], [half, half, c.nerf.depth_max_height_m]]
    return dict(
        status=session.status(),
        T_world_table=session.T_world_table.tolist(),
        workspace_box_table=box,
        camera=session.record["camera"],
        gripper=session.record["gripper"],
        heightmap=dict(size_px=c.heightmap.size_px, metres_per_px=c.heightmap.metres_per_px),
        early_stop=dict(
            confidence=c.declutter.early_stop_confidence,
            min_frames=c.declutter.early_stop_min_frames,
            min_views=c.declutter.early_stop_min_views,
        ),
        error=session.error,
        config=session.record["config"],
    )
