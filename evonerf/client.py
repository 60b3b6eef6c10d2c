"""A typed Python client of `evonerf serve`: make a session, post frames, read the plan, report the grasp.

    from evonerf.client import Client

    session = Client("http://127.0.0.1:8000").create_session(K, width, height, T_world_table=T_world_table)
    for image, T_world_cam in robot.capture():   # the wrist camera's frames along its trajectory
        session.add_frame(image, T_world_cam)
        plan = session.plan()
        if plan.may_stop:
            break
    grasp = plan.grasps[0]
    session.report(grasp.id, robot.grasp(grasp.T_world_grasp, grasp.width))

Every error of the service is raised as `ServiceError` with its HTTP status, the field at fault and the message.
"""

from __future__ import annotations

import base64
import io
from dataclasses import dataclass

import cv2
import numpy as np

from radnet.heightmap import TopDownGrasp

__all__ = ["Client", "RemoteSession", "Plan", "PlannedGrasp", "ServiceError"]


class ServiceError(Exception):
    """An error response of the service."""

    def __init__(self, status: int, field: str, message: str) -> None:
        super().__init__(f"HTTP {status} ({field}): {message}")
        self.status, self.field, self.message = status, field, message


@dataclass
class PlannedGrasp:
    """A grasp of the plan: report its `id` with the outcome."""

    id: str
    confidence: float
    width: float
    """jaw opening, metres"""
    T_world_grasp: np.ndarray
    """(4, 4) in the robot's world: x the closing axis, z the approach (down onto the table)"""
    table: TopDownGrasp
    """the same grasp in the table frame"""

    @classmethod
    def from_json(cls, data: dict) -> PlannedGrasp:
        t = data["table"]
        table = TopDownGrasp(t["x"], t["y"], t["z"], t["theta"], data["width"], data["confidence"])
        return cls(data["id"], data["confidence"], data["width"], np.asarray(data["T_world_grasp"]), table)


@dataclass
class Plan:
    """Rad-Net's plan on the session's NeRF at one step."""

    plan_id: int
    step: int
    frames_seen: int
    frame_events: list[int]
    """event numbers (`add_frame`'s return values) of the frames the NeRF had trained on, in its order"""
    grasps: list[PlannedGrasp]
    """grasps at least `planner.min_confidence` confident, best first"""
    best: PlannedGrasp | None
    """Rad-Net's best grasp however low its confidence (None on an empty table)"""
    may_stop: bool
    """capture may stop: the pass has `declutter.early_stop_min_frames` frames, the NeRF `early_stop_min_views` in
    all, and the best grasp is confident enough (`declutter.early_stop_confidence`)"""
    compute_s: float


class RemoteSession:
    """One session of a service; made by `Client.create_session` or `Client.session`."""

    def __init__(self, client: Client, session_id: str, key: str) -> None:
        self.client, self.id, self.key = client, session_id, key

    def _call(self, method: str, path: str, **kwargs):
        headers = {"X-Session-Key": self.key}
        return self.client._call(method, f"/sessions/{self.id}{path}", headers=headers, **kwargs)

    def add_frame(
        self, image: np.ndarray, T_world_cam: np.ndarray, timestamp: float | None = None, encoding: str = "png"
    ) -> int:
        """Post a frame (H, W, 3): uint8 or float in [0, 1]; `png` sends 8 bits, `npy` the array exactly.
        Returns its event number once the service has kept it."""
        image = np.asarray(image)
        if encoding == "npy":
            buffer = io.BytesIO()
            np.save(buffer, image, allow_pickle=False)
            data = buffer.getvalue()
        elif encoding in ("png", "jpeg"):
            if image.dtype != np.uint8:
                image = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            ok, encoded = cv2.imencode(f".{encoding}", cv2.cvtColor(image[..., :3], cv2.COLOR_RGB2BGR))
            if not ok:
                raise ValueError(f"the image could not be encoded as {encoding}")
            data = encoded.tobytes()
        else:
            raise ValueError(f"encoding must be png, jpeg or npy, got {encoding!r}")
        body = dict(
            image=base64.b64encode(data).decode(),
            encoding=encoding,
            T_world_cam=np.asarray(T_world_cam, dtype=np.float64).tolist(),
            timestamp=timestamp,
        )
        return self._call("POST", "/frames", json=body).json()["event"]

    def train(self, steps: int) -> int:
        """Train `steps` steps now (a robot on a simulated clock); returns the NeRF's step."""
        return self._call("POST", "/train", json={"steps": int(steps)}).json()["step"]

    def plan(self, fresh: bool = False) -> Plan:
        """The current plan; `fresh` plans on every frame received (it waits for the heightmap and Rad-Net)."""
        data = self._call("GET", "/plan", params={"fresh": str(bool(fresh)).lower()}).json()
        return Plan(
            data["plan_id"],
            data["step"],
            data["frames_seen"],
            data["frame_events"],
            [PlannedGrasp.from_json(g) for g in data["grasps"]],
            None if data["best"] is None else PlannedGrasp.from_json(data["best"]),
            data["may_stop"],
            data["compute_s"],
        )

    def maps(self, heatmap: bool = False) -> dict[str, np.ndarray]:
        """The latest plan's `heightmap` (H, W) float32, table frame, NaN = no surface (and Rad-Net's `heatmap`)."""
        response = self._call("GET", "/maps", params={"heatmap": str(bool(heatmap)).lower()})
        with np.load(io.BytesIO(response.content), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}

    def report(self, grasp_id: str, success: bool, changed_boxes: list | None = None) -> dict:
        """Report an executed grasp; `changed_boxes` ([min xyz, max xyz] world boxes) if the robot knows what
        changed, else the service resets the grasped footprint and detects the rest on the next frames."""
        boxes = None if changed_boxes is None else [[np.asarray(b).tolist() for b in box] for box in changed_boxes]
        body = dict(grasp_id=grasp_id, success=bool(success), changed_boxes=boxes)
        return self._call("POST", "/outcomes", json=body).json()

    def status(self) -> dict:
        return self._call("GET", "").json()

    def delete(self) -> None:
        self._call("DELETE", "")


class Client:
    """The service at `url` (e.g. http://127.0.0.1:8000), with its `token` if it has one."""

    def __init__(self, url: str, token: str | None = None, timeout_s: float = 300.0) -> None:
        import httpx

        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=timeout_s)

    def _call(self, method: str, path: str, **kwargs):
        response = self.http.request(method, path, **kwargs)
        if response.status_code >= 400:
            try:
                body = response.json()
                raise ServiceError(response.status_code, body.get("field", "?"), body.get("error", response.text))
            except ValueError:
                raise ServiceError(response.status_code, "?", response.text) from None
        return response

    def health(self) -> dict:
        return self._call("GET", "/health").json()

    def metrics(self) -> dict:
        return self._call("GET", "/metrics").json()

    def create_session(
        self,
        K: np.ndarray,
        width: int,
        height: int,
        T_world_table: np.ndarray | None = None,
        gripper: str = "yumi",
        seed: int = 0,
        background_training: bool = True,
        overrides: dict | None = None,
    ) -> RemoteSession:
        """A new session for one camera (intrinsics `K`, image size) over one table (`T_world_table`)."""
        body = dict(
            camera=dict(K=np.asarray(K, dtype=np.float64).tolist(), width=int(width), height=int(height)),
            T_world_table=np.eye(4).tolist() if T_world_table is None else np.asarray(T_world_table).tolist(),
            gripper=gripper,
            seed=int(seed),
            background_training=background_training,
            overrides=overrides or {},
        )
        data = self._call("POST", "/sessions", json=body).json()
        return RemoteSession(self, data["session_id"], data["session_key"])

    def session(self, session_id: str, key: str) -> RemoteSession:
        """A session made earlier (after the robot's own restart, say)."""
        return RemoteSession(self, session_id, key)

    def close(self) -> None:
        self.http.close()
