"""The service: a robot's round over HTTP, bad input that changes nothing, safety, the page, and state that
survives SIGKILL; the simulated robot through `--service local` records what the in-process loop records."""

import base64
import io
import json
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import torch
import yaml
from nerf_scenes import render_view, ring_cameras
from test_declutter import TINY as LOOP_TINY

import configs
from evonerf.cli import main
from evonerf.client import Client, ServiceError
from evonerf.config import Config
from evonerf.declutter.remote import LocalService
from evonerf.nerf.trainer import NeRFTrainer
from radnet.model import RadNet

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note on httpx's successor
    from fastapi.testclient import TestClient

from evonerf.service.app import Service, create_app  # noqa: E402

CAMERAS = ring_cameras(8)  # the analytic sphere scene of the NeRF tests: something to grasp
W, H, K = CAMERAS[0].width, CAMERAS[0].height, CAMERAS[0].K
TINY = {
    "heightmap": {"size_px": 32, "metres_per_px": 0.018},
    "radnet": LOOP_TINY["radnet"],
    "nerf": LOOP_TINY["nerf"],
    "planner": {"min_confidence": 0.0},
    "grasps": {"gripper": {"max_width_m": 0.08, "palm_width_m": 0.1}},  # jaws that open over two 1.8 cm pixels
    "service": {"plan_every_steps": 4, "checkpoint_every_s": 0.2, "max_upload_bytes": 400_000, "change_frames": 2},
}


def _config() -> Config:
    return configs.from_dict(Config, configs.merge(configs.load_preset("cpu"), TINY))


def _net() -> RadNet:
    """An untrained Rad-Net, the same whatever ran before (it draws from torch's global generator)."""
    with torch.random.fork_rng():
        torch.manual_seed(0)
        return RadNet(_config().radnet)


def _pose(view: int) -> np.ndarray:
    return CAMERAS[view % len(CAMERAS)].T_world_cam


def _image(view: int) -> np.ndarray:
    return render_view(CAMERAS[view % len(CAMERAS)])[0].astype(np.float32)


def _frame(seed: int = 0, image=None, pose=None, encoding="npy") -> dict:
    image = _image(seed) if image is None else image
    buffer = io.BytesIO()
    np.save(buffer, image)
    data = buffer.getvalue() if encoding == "npy" else image
    return dict(
        image=base64.b64encode(data).decode(),
        encoding=encoding,
        T_world_cam=(_pose(seed) if pose is None else pose).tolist(),
    )


@pytest.fixture()
def a_block_is_seen(monkeypatch):
    """Every session's heightmap shows one block, 2 × 2 pixels and 6 cm high, at the table's centre, so its plan has a
    grasp: the analytic sphere is wider than any jaws open, and what 40 steps of 4 views leave besides it (fog columns
    an untrained net may plan on) changes with every random draw of the engine."""

    def render_heightmap(self, grid_xy, table_z_m=0.0):
        x, y = grid_xy
        return np.where((np.abs(x) < 0.018) & (np.abs(y) < 0.018), 0.06, 0.0).astype(np.float32)

    monkeypatch.setattr(NeRFTrainer, "render_heightmap", render_heightmap)


@pytest.fixture()
def api(tmp_path):
    config = _config()
    service = Service(tmp_path / "state", config, _net())
    with TestClient(create_app(service)) as client:
        yield client, service


def _session(client, background=False, **extra) -> tuple[str, dict]:
    body = dict(camera=dict(K=K.tolist(), width=W, height=H), background_training=background, **extra)
    reply = client.post("/sessions", json=body)
    assert reply.status_code == 201, reply.json()
    return reply.json()["session_id"], {"X-Session-Key": reply.json()["session_key"]}


def test_a_round_over_http_frames_train_plan_outcome(api, a_block_is_seen):
    client, service = api
    sid, key = _session(client)
    for view in range(4):
        assert client.post(f"/sessions/{sid}/frames", json=_frame(view), headers=key).status_code == 202
    trained = client.post(f"/sessions/{sid}/train", json={"steps": 40}, headers=key).json()
    assert trained == {"step": 40, "frames_seen": 4}
    plan = client.get(f"/sessions/{sid}/plan", params={"fresh": True}, headers=key).json()
    assert plan["step"] == 40 and plan["frame_events"] == [0, 1, 2, 3]
    assert plan["grasps"]  # planner.min_confidence 0: an untrained net
    grasp = plan["grasps"][0]
    assert np.allclose(np.asarray(grasp["T_world_grasp"])[:3, 3], [grasp["table"][k] for k in "xyz"])
    maps = np.load(io.BytesIO(client.get(f"/sessions/{sid}/maps", headers=key).content))
    assert maps["heightmap"].shape == (32, 32) and int(maps["plan_id"]) == plan["plan_id"]
    box = [[-0.1, -0.1, -0.02], [0.1, 0.1, 0.3]]
    reply = client.post(
        f"/sessions/{sid}/outcomes", json=dict(grasp_id=grasp["id"], success=True, changed_boxes=[box]), headers=key
    )
    assert reply.status_code == 200 and np.allclose(reply.json()["boxes_reset"], [box])
    trainer = service.sessions[sid].trainer
    assert not trainer.trainable_pixels(0).all()  # the reset reached the NeRF
    again = client.post(f"/sessions/{sid}/outcomes", json=dict(grasp_id=grasp["id"], success=True), headers=key)
    assert again.status_code == 422 and again.json()["field"] == "grasp_id"  # reported once


def test_the_table_frame_turns_poses_in_and_grasps_out(api, a_block_is_seen):
    client, service = api
    T_world_table = np.eye(4)
    T_world_table[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_world_table[:3, 3] = [0.6, 0.1, 0.75]  # a table 75 cm up, turned a quarter
    sid, key = _session(client, T_world_table=T_world_table.tolist())
    for view in range(4):
        client.post(f"/sessions/{sid}/frames", json=_frame(view, pose=T_world_table @ _pose(view)), headers=key)
    client.post(f"/sessions/{sid}/train", json={"steps": 40}, headers=key)
    assert np.allclose(service.sessions[sid].trainer.poses[0].numpy(), _pose(0), atol=1e-6)
    plan = client.get(f"/sessions/{sid}/plan", params={"fresh": True}, headers=key).json()
    g = plan["grasps"][0]
    T_table_grasp = np.linalg.inv(T_world_table) @ np.asarray(g["T_world_grasp"])
    assert np.allclose(T_table_grasp[:3, 3], [g["table"][k] for k in "xyz"], atol=1e-9)
    assert np.allclose(T_table_grasp[:3, 2], [0, 0, -1])  # approaching down onto the table


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda f: f.update(_frame(image=np.zeros((H + 1, W, 3), np.float32))), "image"),
        (lambda f: f.update(_frame(image=np.zeros((H, W, 3), np.int16))), "image"),
        (lambda f: f.update(image="not base64!"), "image"),
        (lambda f: f.update(_frame(image=np.full((H, W, 3), 2.0, np.float32))), "image"),
        (lambda f: f.update(T_world_cam=(2 * np.eye(4)).tolist()), "T_world_cam"),
        (lambda f: f.update(T_world_cam=np.full((4, 4), np.nan).tolist()), "T_world_cam"),
        (lambda f: f.update(T_world_cam=[[1, 0], [0, 1]]), "T_world_cam"),
        (lambda f: f.update(encoding="tiff"), "encoding"),
        (lambda f: f.pop("T_world_cam"), "T_world_cam"),
        (lambda f: f.update(rogue=1), "rogue"),
    ],
)
def test_a_bad_frame_is_refused_naming_its_field_and_changes_nothing(api, change, field):
    client, service = api
    sid, key = _session(client)
    client.post(f"/sessions/{sid}/frames", json=_frame(0), headers=key)
    session = service.sessions[sid]
    frame = _frame(1)
    change(frame)
    content = json.dumps(frame)  # NaN too, as Python's json writes it
    reply = client.post(f"/sessions/{sid}/frames", content=content, headers=key | {"content-type": "application/json"})
    assert reply.status_code == 422 and reply.json()["field"] == field, reply.json()
    assert session.frames_received == 1 and session.next_seq == 1
    assert len(list((service.state_dir / "sessions" / sid / "events").iterdir())) == 1
    assert client.post(f"/sessions/{sid}/frames", json=_frame(2), headers=key).status_code == 202  # it goes on


def test_bad_requests_get_a_json_error_naming_what_is_wrong(api):
    client, service = api
    sid, key = _session(client)
    camera = dict(K=K.tolist(), width=W, height=H)
    as_json = key | {"content-type": "application/json"}
    unplanned = dict(grasp_id="p9-g0", success=True)
    ragged = [[1.0, 0.0, 0.0], [0.0, 1.0], [0.0, 0.0, 1.0]]
    cases = [
        (client.post(f"/sessions/{sid}x/frames", json=_frame(0), headers=key), 404, "session_id"),
        (client.post(f"/sessions/{sid}/frames", json=_frame(0)), 403, "X-Session-Key"),
        (client.post(f"/sessions/{sid}/outcomes", json=unplanned, headers=key), 422, "grasp_id"),
        (client.post(f"/sessions/{sid}/frames", content=b"{not json", headers=as_json), 422, "body"),
        (client.post(f"/sessions/{sid}/frames", content=b"x" * 500_000, headers=key), 413, "body"),
        (client.post(f"/sessions/{sid}/train", json={"steps": -1}, headers=key), 422, "steps"),
        (client.post("/sessions", json=dict(camera=dict(camera, K=[[1.0]]))), 422, "camera.K"),
        (client.post("/sessions", json=dict(camera=dict(camera, K=ragged))), 422, "camera.K"),  # a 500 once
        (client.post("/sessions", json=dict(camera=camera, overrides={"nerf": {"lrr": 1}})), 422, "overrides"),
        (client.post("/sessions", json=dict(camera=camera, overrides={"sim": {}})), 422, "overrides.sim"),
        (client.post("/sessions", json=dict(camera=camera, T_world_table=[[0.0] * 4] * 4)), 422, "T_world_table"),
    ]
    for reply, status, field in cases:
        assert (reply.status_code, reply.json()["field"]) == (status, field), reply.json()
        assert reply.json()["error"]
    assert len(service.sessions) == 1 and service.sessions[sid].status()["frames_received"] == 0


def test_the_api_documents_itself(api):
    client, _ = api
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/sessions", "/sessions/{session_id}/frames", "/sessions/{session_id}/plan"} <= set(paths)
    assert client.get("/docs").status_code == 200


def test_sessions_are_isolated(api):
    client, _ = api
    a, key_a = _session(client)
    b, _ = _session(client)
    assert client.get(f"/sessions/{b}", headers=key_a).status_code == 403
    assert client.get(f"/sessions/{b}/maps", headers=key_a).status_code == 403
    assert client.get(f"/sessions/{a}", headers=key_a).status_code == 200


def test_with_a_token_every_request_needs_it(tmp_path):
    config = _config()
    service = Service(tmp_path, config, _net(), token="s3cret")
    with TestClient(create_app(service)) as client:
        assert client.get("/health").status_code == 401
        assert client.get("/health", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get("/health", headers={"Authorization": "Bearer s3cret"}).status_code == 200


def test_serve_refuses_a_public_address_without_a_token(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("EVONERF_TOKEN", raising=False)
    assert main(["serve", "--host", "0.0.0.0", "--state-dir", str(tmp_path)]) == 2
    assert "--token" in capsys.readouterr().err


def test_an_outcome_without_boxes_resets_the_footprint_then_detects_changes(api, a_block_is_seen):
    client, service = api
    sid, key = _session(client)
    for view in range(4):
        client.post(f"/sessions/{sid}/frames", json=_frame(view), headers=key)
    client.post(f"/sessions/{sid}/train", json={"steps": 40}, headers=key)
    grasp = client.get(f"/sessions/{sid}/plan", params={"fresh": True}, headers=key).json()["grasps"][0]
    reply = client.post(f"/sessions/{sid}/outcomes", json=dict(grasp_id=grasp["id"], success=False), headers=key)
    (lo, hi), = reply.json()["boxes_reset"]  # fmt: skip
    assert reply.json()["detection"] and lo[0] < grasp["table"]["x"] < hi[0]  # the jaws' box
    session = service.sessions[sid]
    client.post(f"/sessions/{sid}/frames", json=_frame(5), headers=key)
    client.post(f"/sessions/{sid}/train", json={"steps": 1}, headers=key)
    assert session.status()["frames_held"] == 1 and session.trainer.n_frames == 4  # held for change detection
    client.post(f"/sessions/{sid}/frames", json=_frame(6), headers=key)
    client.post(f"/sessions/{sid}/train", json={"steps": 1}, headers=key)
    assert session.status()["frames_held"] == 0 and session.trainer.n_frames == 6
    assert len(list(session.folder.glob("events/*.reset.json"))) == 1


def test_the_page_shows_the_session(api):
    client, _ = api
    sid, key = _session(client)
    client.post(f"/sessions/{sid}/frames", json=_frame(0), headers=key)
    page = client.get(f"/sessions/{sid}/page", params={"key": key["X-Session-Key"]})
    assert page.status_code == 200 and 'http-equiv="refresh"' in page.text and "view.png?key=" in page.text
    picture = client.get(f"/sessions/{sid}/view.png", params={"key": key["X-Session-Key"]})
    assert picture.status_code == 200, picture.json()
    assert picture.content.startswith(b"\x89PNG")


def _preset(tmp_path) -> str:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(configs.merge(configs.load_preset("cpu"), TINY)))
    return str(path)


def _checkpoint(tmp_path) -> str:
    from radnet.model import save

    path = tmp_path / "net.ckpt"
    save(_net(), path)
    return str(path)


@pytest.mark.slow
def test_nothing_acknowledged_is_lost_when_the_service_is_killed_mid_training(tmp_path):
    state, preset, checkpoint = tmp_path / "state", _preset(tmp_path), _checkpoint(tmp_path)
    with LocalService(state, checkpoint, preset) as service:
        session = Client(service.url).create_session(K, W, H, seed=1)
        for seed in range(4):
            session.add_frame(_image(seed), _pose(seed), encoding="npy")
        deadline = time.monotonic() + 60
        while not (state / "sessions" / session.id / "checkpoint.pt").is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        for seed in range(4, 7):  # acknowledged after the checkpoint, while it trains
            session.add_frame(_image(seed), _pose(seed), encoding="npy")
        assert session.status()["status"]["step"] > 0
        service.kill()
    with LocalService(state, checkpoint, preset) as service:
        again = Client(service.url).session(session.id, session.key)
        status = again.status()["status"]
        assert status["frames_received"] == 7 and status["frames_seen"] + status["frames_queued"] == 7
        first = status["step"]
        deadline = time.monotonic() + 60
        while again.status()["status"]["step"] <= first and time.monotonic() < deadline:
            time.sleep(0.1)
        assert again.status()["status"]["step"] > first  # it trains on
        assert again.plan(fresh=True).frame_events == list(range(7))
        with pytest.raises(ServiceError) as error:
            again.add_frame(_image(0)[:-1], _pose(0))
        assert error.value.status == 422 and error.value.field == "image"


@pytest.mark.slow
def test_the_simulated_robot_through_the_service_records_what_the_loop_records(tmp_path):
    layer = {
        "trajectory": {"n_views": 8, "width_px": 48, "height_px": 27},
        "render": {"spp": 4},
        "heightmap": {"size_px": 64, "metres_per_px": 0.009},
        "declutter": {
            "nerf_step_s": 0.05,
            "early_stop_every": 2,
            "early_stop_min_frames": 2,
            "early_stop_min_views": 2,
            "n_objects": 2,
        },
    }
    (tmp_path / "layer.yaml").write_text(yaml.safe_dump(configs.merge(TINY, layer)))
    args = ["declutter", "--config", str(tmp_path / "layer.yaml"), "--methods", "evonerf", "--captures", "early"]
    args += ["--scenes", "1", "--checkpoint", _checkpoint(tmp_path), "--no-progress"]
    for out, extra in (("loop", []), ("served", ["--service", "local"])):  # each a fresh process, as a user runs
        # them: one inside pytest would take the thread counts earlier tests set, and sum in another order
        command = [sys.executable, "-m", "evonerf", *args, "--out", str(tmp_path / out), *extra]
        run = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr[-2000:]
    for name in ("grasps.jsonl", "rounds.jsonl"):
        loop, served = ([json.loads(line) for line in (tmp_path / run / name).open()] for run in ("loop", "served"))
        for record in loop + served:
            record.pop("compute_s")
        assert loop == served
    grasps = [json.loads(line) for line in (tmp_path / "served" / "grasps.jsonl").open()]
    assert any(g["grasp"] is not None for g in grasps)  # outcomes went through the service too
