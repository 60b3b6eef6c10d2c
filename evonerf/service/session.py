"""One robot's table in the service: its NeRF, the frames and outcomes it was sent, its plans — kept on disk.

A session folder (`STATE/sessions/<id>/`):

    session.json                 the creation request, the resolved config and the session key
    events/000012.frame.npz      an acknowledged frame: image (H, W, 3) float32, T_table_cam, timestamp
    events/000013.outcome.json   an executed grasp, its success, and the table-frame boxes reset for it
    events/000014.reset.json     boxes change detection found on the frames after an outcome
    checkpoint.pt                the trainer's `state_dict` and the last event it reflects
    planned.json                 the grasps planned since the last outcome (an outcome must name one)

Every event is written durably before it is acknowledged and then applied in order (frames join the NeRF,
outcomes reset it). The checkpoint is rewritten now and then; a restart loads it and replays the events after
it, so nothing acknowledged is lost, only training steps since the checkpoint. Inside, everything is in the
table frame (z up, origin on the table top at the workspace centre): the frame of `evonerf.nerf`.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import logging
import math
import re
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

import configs
from configs import InputError
from evonerf.camera import Camera

__all__ = ["Session", "Plan", "check_rigid", "grasp_pose", "RequestError", "UnknownGrasp"]

log = logging.getLogger(__name__)

_EVENT = re.compile(r"^(\d{6,})\.(frame\.npz|outcome\.json|reset\.json)$")


_CHECKPOINTED = ("processed", "awaiting_detection", "plan_counter", "pass_frames", "frames_trained")
"""what a checkpoint keeps besides the trainer's state and the held frames' event numbers"""


class RequestError(InputError):
    """A request the session refuses, naming the field that is wrong."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


class UnknownGrasp(RequestError):
    """An outcome names a grasp this session never planned."""


def check_rigid(T: np.ndarray, name: str) -> np.ndarray:
    """`T` as a (4, 4) float64 rigid transform, or an InputError naming `name` and what is wrong."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise RequestError(name, f"a pose is a 4×4 matrix, got shape {T.shape}")
    if not np.isfinite(T).all():
        raise RequestError(name, "holds NaN or inf")
    R = T[:3, :3]
    if not np.allclose(T[3], (0, 0, 0, 1)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise RequestError(name, "not a rigid transform (rotation orthonormal with det +1, last row 0 0 0 1)")
    return T


def grasp_pose(T_world_table: np.ndarray, grasp) -> np.ndarray:
    """T_world_grasp (4, 4) of a table-frame `TopDownGrasp`: x the closing axis, z the approach."""
    return T_world_table @ grasp.T_world_grasp()


def _transform_box(T_b_a: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box in frame b around the eight corners of a box (lo, hi) in frame a."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    corners = np.array([[(lo, hi)[k >> i & 1][i] for i in range(3)] for k in range(8)])
    corners = corners @ T_b_a[:3, :3].T + T_b_a[:3, 3]
    return corners.min(0), corners.max(0)


@dataclass
class Plan:
    """Rad-Net's grasps on the session's heightmap at one moment of training."""

    id: int
    step: int
    frames_seen: int
    heightmap: np.ndarray
    """(H, W) float32, table frame, NaN = no surface"""
    grasps: list
    """every `TopDownGrasp` Rad-Net returned (table frame), best first, however low its confidence"""
    grasp_ids: list[str]
    may_stop: bool
    seconds: float
    """compute time of the plan (heightmap render + Rad-Net)"""
    heatmap: np.ndarray | None = None
    """Rad-Net's location heatmap, computed when first asked for"""

    @classmethod
    def nothing(cls, step: int, shape: tuple[int, int]) -> Plan:
        """Plan 0: nothing planned yet (since the session began or since the last outcome)."""
        return cls(0, step, 0, np.full(shape, np.nan, np.float32), [], [], False, 0.0)


class Session:
    """A session, created from a request (`Session.create`) or reopened from its folder (`Session.open`).

    Args:
        folder: the session's folder.
        record: what `session.json` holds (id, key, T_world_table, camera, seed, background_training, config).
        net: the Rad-Net every session plans with.
    """

    def __init__(self, folder: Path, record: dict, net) -> None:
        from evonerf.config import Config
        from evonerf.nerf.trainer import NeRFTrainer
        from evonerf.planners import RadNetPlanner
        from radnet.heightmap import HeightmapSpec

        self.folder, self.record = Path(folder), record
        self.id, self.key = record["id"], record["key"]
        self.config = configs.from_dict(Config, record["config"])
        self.T_world_table = np.asarray(record["T_world_table"], dtype=np.float64)
        self.T_table_world = np.linalg.inv(self.T_world_table)
        cam = record["camera"]
        self.K, self.width, self.height = np.asarray(cam["K"], np.float64), int(cam["width"]), int(cam["height"])
        self.background_training = bool(record["background_training"])
        self.spec = HeightmapSpec.from_config(self.config.heightmap)
        self.trainer = NeRFTrainer(self.config.nerf, device=self.config.device, seed=int(record["seed"]))
        radnet = RadNetPlanner.from_config(net, self.config)
        self.min_confidence, radnet.min_confidence = radnet.min_confidence, 0.0  # the plan keeps every grasp
        self.radnet = radnet
        self.lock = threading.RLock()  # the NeRF, the plan and the applied events
        self._waiting, self._waiting_count = 0, threading.Lock()  # requests waiting for `lock`
        self._write_lock = threading.Lock()  # event numbers and files, in order
        self._queue: deque = deque()  # (seq, kind, path) written, not yet applied
        self.next_seq = 0
        self.processed = -1  # the last event applied
        self.held: list[tuple[int, np.ndarray, Camera]] = []  # frames waiting for change detection
        self.awaiting_detection = False
        self.plan: Plan | None = None
        self.plan_counter = 0
        self.planned: dict[str, dict] = {}
        self._plan_heightmaps: dict[str, np.ndarray] = {}
        self.pass_frames = 0  # frames since the last outcome
        self.frames_trained: list[int] = []  # event numbers of the NeRF's frames, in its order
        self.plan_seconds: deque = deque(maxlen=200)
        self.last_checkpoint = time.monotonic()
        self.checkpointed = (-1, -1)  # (processed, step) of the last checkpoint
        self.frames_received = 0
        self.error: str | None = None
        """the background trainer's last failure on this session, if any"""

    # -- opening ---------------------------------------------------------------------------------
    @classmethod
    def create(cls, folder: Path, record: dict, net) -> Session:
        """A new session: its folder and `session.json` are written before it is returned."""
        session = cls(folder, record, net)  # a bad config fails here, before anything is written
        (session.folder / "events").mkdir(parents=True, exist_ok=False)
        configs.atomic_write(session.folder / "session.json", json.dumps(record, indent=1), durable=True)
        return session

    @classmethod
    def open(cls, folder: Path, net) -> Session:
        """Reopen a session folder: the checkpoint, then every event after it, in order."""
        folder = Path(folder)
        session = cls(folder, json.loads((folder / "session.json").read_text()), net)
        events = sorted(
            (int(m[1]), m[2], folder / "events" / m[0])
            for m in (_EVENT.match(p.name) for p in (folder / "events").iterdir())
            if m
        )
        held: list[int] = []
        if (folder / "checkpoint.pt").is_file():
            state = torch.load(folder / "checkpoint.pt", map_location=session.config.device, weights_only=True)
            session.trainer.load_state_dict(state["trainer"])
            held = list(state["held"])
            for name in _CHECKPOINTED:
                setattr(session, name, state[name])
            session.checkpointed = (session.processed, session.trainer.step)
        by_seq = {seq: (kind, path) for seq, kind, path in events}
        for seq in held:
            image, camera = session._read_frame(by_seq[seq][1])
            session.held.append((seq, image, camera))
        session._queue.extend(e for e in events if e[0] > session.processed)
        session.next_seq = events[-1][0] + 1 if events else 0
        session.frames_received = sum(kind == "frame.npz" for _, kind, _ in events)
        if (folder / "planned.json").is_file():
            session.planned = json.loads((folder / "planned.json").read_text())
        numbers = [int(grasp_id.split("-")[0][1:]) for grasp_id in session.planned]
        session.plan_counter = max([session.plan_counter, *numbers])  # plans after the checkpoint keep their ids
        with session.lock:
            session._apply_events(replay=True)
        log.info("session %s reopened: %d frames, step %d", session.id, session.trainer.n_frames, session.trainer.step)
        return session

    # -- what the robot sends --------------------------------------------------------------------
    def add_frame(self, image: np.ndarray, T_world_cam: np.ndarray, timestamp: float | None) -> int:
        """Keep a frame (written durably before this returns); returns its event number. The NeRF takes it next."""
        image = np.asarray(image)
        if image.dtype == np.uint8:
            image = image.astype(np.float32) / 255.0
        if image.dtype not in (np.float32, np.float64):
            raise RequestError("image", f"dtype must be uint8 or float32, got {image.dtype}")
        if image.ndim == 3 and image.shape[2] == 4:
            image = image[..., :3]
        if image.shape != (self.height, self.width, 3):
            expected = (self.height, self.width, 3)
            raise RequestError("image", f"shape {image.shape}, the session's camera takes {expected}")
        image = image.astype(np.float32)
        if not np.isfinite(image).all() or image.min() < 0 or image.max() > 1:
            raise RequestError("image", "float values must be finite and in [0, 1]")
        T_table_cam = self.T_table_world @ check_rigid(T_world_cam, "T_world_cam")
        if timestamp is not None and not math.isfinite(timestamp):
            raise RequestError("timestamp", "must be a finite number of seconds")
        buffer = io.BytesIO()
        np.savez(buffer, image=image, T_table_cam=T_table_cam, timestamp=np.float64(timestamp or math.nan))
        with self._write_lock:
            seq = self.next_seq
            path = self.folder / "events" / f"{seq:06d}.frame.npz"
            configs.atomic_write(path, buffer.getvalue(), durable=True)
            self.next_seq += 1
            self._queue.append((seq, "frame.npz", path))
            self.frames_received += 1
        return seq

    def add_outcome(self, grasp_id: str, success: bool, boxes_world: list | None) -> dict:
        """Apply an executed grasp: reset the boxes the robot names (world frame), or, when it names none, the
        removed object's footprint and the open jaws, then detect what else changed on the next frames."""
        with self._request_lock():
            if grasp_id not in self.planned:
                raise UnknownGrasp("grasp_id", f"'{grasp_id}' was never planned in this session (or already reported)")
            grasp = self._grasp_of(self.planned[grasp_id])
            if boxes_world is not None:
                boxes = []
                for i, (lo, hi) in enumerate(boxes_world):
                    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
                    if lo.shape != (3,) or hi.shape != (3,) or not np.isfinite([lo, hi]).all() or not (lo < hi).all():
                        raise RequestError(f"changed_boxes.{i}", "need finite [min xyz, max xyz] with min < max")
                    boxes.append(_transform_box(self.T_table_world, lo, hi))
                detect = False
            else:
                boxes = [self._removal_box(grasp_id, grasp, success)]
                detect = self.config.service.change_frames > 0
            self._apply_events()  # the pass's frames join before the reset, as in the loop
            record = dict(
                grasp_id=grasp_id,
                grasp=self.planned[grasp_id],
                success=bool(success),
                boxes=[[lo.tolist(), hi.tolist()] for lo, hi in boxes],
                detect=detect,
            )
            seq = self._write_event("outcome.json", record)
            self._apply_events()
            return {"seq": seq, "boxes_reset": [self._box_to_world(lo, hi) for lo, hi in boxes], "detection": detect}

    def train(self, steps: int) -> int:
        """Take the queued frames, then train `steps` steps now (robots on a simulated clock); returns the step."""
        with self._request_lock():
            self._apply_events()
            if steps > 0 and self.trainer.n_frames:
                self.trainer.train(steps)
            return self.trainer.step

    # -- what the service does by itself ----------------------------------------------------------
    def background_step(self) -> bool:
        """One chunk of background training, and a plan refresh when due; False if there was nothing to train."""
        with self.lock:
            if self._waiting or not self.background_training:  # a request is waiting: it goes first
                return False
            self._apply_events()
            if not self.trainer.n_frames:
                return False
            self.trainer.train(self.config.service.train_chunk_steps)
            if self.plan is None or self.trainer.step - self.plan.step >= self.config.service.plan_every_steps:
                self._make_plan()
            return True

    def current_plan(self, fresh: bool) -> Plan:
        """The latest plan; a new one if `fresh`, or if none is current and the session does not train itself."""
        if not fresh and self.background_training:  # read without the lock: polling never waits for training
            plan = self.plan
            return plan if plan is not None else Plan.nothing(self.trainer.step, self.spec.shape)
        with self._request_lock():
            self._apply_events()
            current = self.plan is not None and (self.plan.step, self.plan.frames_seen) == (
                self.trainer.step,
                self.trainer.n_frames,
            )
            if self.plan is None or (not current and (fresh or not self.background_training)):
                self._make_plan()
            return self.plan

    def heatmap(self, plan: Plan) -> np.ndarray:
        """Rad-Net's location heatmap of `plan`'s heightmap (computed once)."""
        if plan.heatmap is None:
            seen = np.isfinite(plan.heightmap).any()  # a fresh NeRF has seen nothing yet: nothing to grasp
            empty = np.zeros(self.spec.shape, np.float32)
            plan.heatmap = self.radnet.heatmap(plan.heightmap, self.spec) if seen else empty
        return plan.heatmap

    def checkpoint(self, force: bool = False) -> bool:
        """Write the checkpoint if anything changed since the last one (and it is due, unless `force`)."""
        with self.lock:
            mark = (self.processed, self.trainer.step)
            due = force or time.monotonic() - self.last_checkpoint >= self.config.service.checkpoint_every_s
            if mark == self.checkpointed or not due:
                return False
            state = copy.deepcopy({name: getattr(self, name) for name in _CHECKPOINTED})
            state["trainer"], state["held"] = self.trainer.state_dict(), [seq for seq, _, _ in self.held]  # copies
            self.checkpointed, self.last_checkpoint = mark, time.monotonic()
        buffer = io.BytesIO()
        torch.save(state, buffer)  # outside the lock: training goes on while it is written
        configs.atomic_write(self.folder / "checkpoint.pt", buffer.getvalue(), durable=True)
        return True

    def status(self) -> dict:
        """Counts a robot or a person wants: frames, steps, the plan's age, latency."""
        latency = sorted(self.plan_seconds)
        plan = self.plan
        return dict(
            session_id=self.id,
            frames_received=self.frames_received,
            frames_queued=len(self._queue),
            frames_held=len(self.held),
            frames_seen=self.trainer.n_frames,
            step=self.trainer.step,
            train_seconds=round(self.trainer.train_seconds, 3),
            steps_per_s=round(self.trainer.step / self.trainer.train_seconds, 3) if self.trainer.train_seconds else 0,
            plan_id=None if plan is None else plan.id,
            plan_step=None if plan is None else plan.step,
            plan_compute_s_p50=round(latency[len(latency) // 2], 4) if latency else None,
            background_training=self.background_training,
            awaiting_detection=self.awaiting_detection,
        )

    # -- inside --------------------------------------------------------------------------------
    @contextlib.contextmanager
    def _request_lock(self):
        """The session lock for a request. Python's locks are not fair: the background trainer, which takes the
        lock again the moment it lets it go, skips the session while a request waits for it."""
        with self._waiting_count:
            self._waiting += 1
        try:
            with self.lock:
                yield
        finally:
            with self._waiting_count:
                self._waiting -= 1

    def _write_event(self, kind: str, record: dict) -> int:
        with self._write_lock:
            seq = self.next_seq
            path = self.folder / "events" / f"{seq:06d}.{kind}"
            configs.atomic_write(path, json.dumps(record), durable=True)
            self.next_seq += 1
            self._queue.append((seq, kind, path))
        return seq

    def _read_frame(self, path: Path) -> tuple[np.ndarray, Camera]:
        with np.load(path) as data:
            return data["image"], Camera(self.K, data["T_table_cam"], self.width, self.height)

    def _apply_events(self, replay: bool = False) -> None:
        """Apply the written events in order; then, live, run change detection once enough frames wait for it."""
        while self._queue:
            seq, kind, path = self._queue[0]
            if kind == "frame.npz":
                image, camera = self._read_frame(path)
                if self.awaiting_detection:
                    self.held.append((seq, image, camera))
                else:
                    self._train_on(seq, image, camera)
                self.pass_frames += 1
            else:
                record = json.loads(path.read_text())
                if kind == "outcome.json":
                    self._release_held()  # a second grasp before enough frames: no detection for the first
                    self.plan, self.pass_frames = None, 0
                    if not replay:  # planned.json is rewritten after every change: on replay it is already right
                        self.planned = {}
                        configs.atomic_write(self.folder / "planned.json", "{}", durable=True)
                for lo, hi in record["boxes"]:
                    self.trainer.reset_region(np.asarray(lo), np.asarray(hi))
                if kind == "outcome.json":
                    self.awaiting_detection = record["detect"]
                else:
                    self._release_held()
            self._queue.popleft()
            self.processed = seq
        if not replay and self.awaiting_detection and len(self.held) >= self.config.service.change_frames:
            self._detect_changes()

    def _train_on(self, seq: int, image: np.ndarray, camera: Camera) -> None:
        self.trainer.add_frame(image, camera.T_world_cam, camera.K)
        self.frames_trained.append(seq)

    def _release_held(self) -> None:
        for seq, image, camera in self.held:
            self._train_on(seq, image, camera)
        self.held, self.awaiting_detection = [], False

    def _detect_changes(self) -> None:
        from evonerf.nerf.evolve import detect_changes

        images, cameras = [h[1] for h in self.held], [h[2] for h in self.held]
        changes = detect_changes(self.trainer, images, cameras, self.spec.pixel_centres_world(), self.config.evolve)
        log.info("session %s: change detection on %d frames found %d boxes", self.id, len(images), len(changes.boxes))
        self._write_event("reset.json", {"boxes": [[lo.tolist(), hi.tolist()] for lo, hi in changes.boxes]})
        self._apply_events()

    def _make_plan(self) -> None:
        start = time.perf_counter()
        n = self.trainer.n_frames
        heightmap = (
            self.trainer.render_heightmap(self.spec.pixel_centres_world())
            if n
            else np.full(self.spec.shape, np.nan, np.float32)
        )
        grasps, _ = self.radnet.plan(heightmap, self.spec)
        self.plan_counter += 1
        ids = [f"p{self.plan_counter}-g{k}" for k in range(len(grasps))]
        c = self.config.declutter
        best = grasps[0].confidence if grasps else 0.0
        enough_frames = self.pass_frames >= c.early_stop_min_frames and n >= c.early_stop_min_views
        may_stop = enough_frames and best >= c.early_stop_confidence
        seconds = time.perf_counter() - start
        self.plan = Plan(self.plan_counter, self.trainer.step, n, heightmap, grasps, ids, may_stop, seconds)
        self.plan_seconds.append(seconds)
        self.planned.update({i: self._grasp_json(g) for i, g in zip(ids, grasps)})
        self._plan_heightmaps[f"p{self.plan_counter}"] = heightmap
        while len(self._plan_heightmaps) > 8:  # the footprint of a grasp reported without boxes; the newest plans
            del self._plan_heightmaps[next(iter(self._plan_heightmaps))]
        configs.atomic_write(self.folder / "planned.json", json.dumps(self.planned), durable=True)

    @staticmethod
    def _grasp_json(grasp) -> dict:
        return {k: float(getattr(grasp, k)) for k in ("x", "y", "z", "theta", "width", "confidence")}

    @staticmethod
    def _grasp_of(record: dict):
        from radnet.heightmap import TopDownGrasp

        return TopDownGrasp(**record)

    def _box_to_world(self, lo, hi) -> list:
        lo, hi = _transform_box(self.T_world_table, lo, hi)
        return [lo.tolist(), hi.tolist()]

    def _removal_box(self, grasp_id: str, grasp, success: bool):
        """The box a grasp the robot says nothing else about disturbed: the open jaws, and, if it lifted
        something, the connected footprint higher than `footprint_min_height_m` under its centre."""
        from evonerf.nerf.evolve import removal_box

        points = [grasp.open_jaws_xy()]
        heightmap = self._plan_heightmaps.get(grasp_id.split("-")[0])
        if success and heightmap is not None:
            tall = (np.nan_to_num(heightmap, nan=0.0) > self.config.service.footprint_min_height_m).astype(np.uint8)
            _, labels = cv2.connectedComponents(tall, connectivity=8)
            u, v = (int(round(float(a))) for a in self.spec.world_to_pixel(grasp.x, grasp.y))
            if 0 <= u < tall.shape[1] and 0 <= v < tall.shape[0] and labels[v, u]:
                x, y = self.spec.pixel_centres_world()
                sel = labels == labels[v, u]
                points.append(np.stack([x[sel], y[sel]], -1))
        return removal_box(np.concatenate(points), self.config.evolve)
