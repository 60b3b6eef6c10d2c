"""The `evonerf` method through the service: the simulated robot drives `evonerf serve` as a real one would.

`ServicePerception` posts each rendered frame with its recorded pose, asks the service to train as many steps as
the simulated clock allows, reads its plan and heightmap, and reports each executed grasp with the boxes the
simulator knows changed. `ServicePlanner` hands the loop the grasps the service planned on the heightmap it
served. With the same seed the records equal those of the in-process `evonerf` method (`--service local`).
`LocalService` starts `evonerf serve` on a free loopback port for as long as a run needs it.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import configs
from configs import InputError
from datasets.trajectory import intrinsics
from evonerf.declutter.methods import Method

__all__ = ["ServicePerception", "ServicePlanner", "LocalService", "service_method"]

SERVICE_SECTIONS = ("nerf", "evolve", "heightmap", "predict", "planner", "grasps", "declutter")
"""sections the simulated robot sends as its session's overrides, so the service plans as this run would"""


class ServicePerception:
    """The evolving NeRF of one round, in a session of the service at `client`."""

    takes_frames = True

    def __init__(self, client, config, seed: int) -> None:
        self.client, self.config, self.seed = client, config, seed
        self.session = None
        self.steps = 0
        self.frames_held = 0  # one session a round: every frame of its passes
        self.plan = None
        self.heightmap_m: np.ndarray | None = None
        self.heatmap_m: np.ndarray | None = None

    def begin_pass(self) -> None:
        if self.session is None:  # one session a round: the NeRF evolves across its passes
            t = self.config.trajectory
            overrides = {s: configs.to_dict(getattr(self.config, s)) for s in SERVICE_SECTIONS}
            self.session = self.client.create_session(
                intrinsics(t), t.width_px, t.height_px, seed=self.seed, background_training=False, overrides=overrides
            )

    def observe(self, table, camera, T_world_cam_believed: np.ndarray, seed: int) -> None:
        self.session.add_frame(table.render(camera, seed), T_world_cam_believed, encoding="npy")
        self.frames_held += 1

    def train(self, steps: int) -> None:
        if steps > 0:
            self.steps = self.session.train(steps)

    def heightmap(self, table) -> np.ndarray:
        """The service's heightmap of a fresh plan (the plan is kept for `ServicePlanner`)."""
        self.plan = self.session.plan(fresh=True)
        maps = self.session.maps(heatmap=self.config.declutter.pictures)
        if int(maps["plan_id"]) != self.plan.plan_id:
            raise RuntimeError("the service's maps are of another plan than the one just read")
        self.heightmap_m, self.heatmap_m = maps["heightmap"], maps.get("heatmap")
        return self.heightmap_m

    def after_grasp(self, grasp, success: bool, boxes: list) -> None:
        if grasp is not None:
            ids = [g.id for g in self.plan.grasps if g.table is grasp]
            self.session.report(ids[0], success, [[lo, hi] for lo, hi in boxes])

    def close(self) -> None:
        if self.session is not None:
            self.session.delete()


class ServicePlanner:
    """The grasps the service planned on the heightmap `perception` last served; `judge=True` returns its
    best grasp however low its confidence (the early-stop check), else those above `planner.min_confidence`."""

    def __init__(self, perception: ServicePerception, judge: bool) -> None:
        self.perception, self.judge = perception, judge

    def plan(self, heightmap_m: np.ndarray, spec) -> tuple[list, np.ndarray]:
        if heightmap_m is not self.perception.heightmap_m:
            raise InputError("ServicePlanner plans only on the heightmap the service just served")
        plan = self.perception.plan
        grasps = ([plan.best] if plan.best is not None else []) if self.judge else plan.grasps
        return [g.table for g in grasps], np.array([g.confidence for g in grasps], dtype=np.float32)

    def heatmap(self, heightmap_m: np.ndarray, spec) -> np.ndarray:
        if heightmap_m is not self.perception.heightmap_m or self.perception.heatmap_m is None:
            raise InputError("ServicePlanner has Rad-Net's heatmap only of the heightmap the service just served")
        return self.perception.heatmap_m


def service_method(client, config, seed: int) -> Method:
    """The `evonerf` method run through the service at `client`."""
    perception = ServicePerception(client, config, seed)
    return Method("evonerf", perception, ServicePlanner(perception, judge=False), ServicePlanner(perception, True))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalService:
    """`evonerf serve` in a child process on a free loopback port, stopped on exit (a context manager).

    Args:
        state_dir: its state folder (None: a temporary one, removed on exit).
        checkpoint: the Rad-Net checkpoint it loads (None: the shipped one).
        preset: its config preset (sessions send their sections anyway).
        start_timeout_s: how long to wait for it to answer.
    """

    def __init__(
        self, state_dir: Path | None = None, checkpoint: Path | None = None, preset: str = "cpu", start_timeout_s=120
    ) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="evonerf-service-") if state_dir is None else None
        self.state_dir = Path(self._tmp.name if self._tmp else state_dir)
        self.checkpoint, self.preset, self.start_timeout_s = checkpoint, preset, start_timeout_s
        self.process: subprocess.Popen | None = None
        self.url = ""

    def __enter__(self) -> LocalService:
        port = free_port()
        command = [sys.executable, "-m", "evonerf", "serve", "--port", str(port), "--state-dir", str(self.state_dir)]
        command += ["--preset", self.preset] + (["--checkpoint", str(self.checkpoint)] if self.checkpoint else [])
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self._stderr = open(self.state_dir / "serve.stderr", "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=self._stderr)
        self.url = f"http://127.0.0.1:{port}"
        self._wait()
        return self

    def _wait(self) -> None:
        import httpx

        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                tail = (self.state_dir / "serve.stderr").read_text(errors="replace")[-2000:]
                raise RuntimeError(f"evonerf serve exited ({self.process.returncode}): {tail}")
            try:
                if httpx.get(f"{self.url}/health", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"evonerf serve did not answer at {self.url} within {self.start_timeout_s} s")

    def kill(self) -> None:
        """SIGKILL: what a crash does."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def __exit__(self, *exc) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()
        self._stderr.close()
        if self._tmp is not None:
            self._tmp.cleanup()
