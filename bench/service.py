"""The service's speed on loopback: frames ingested per second and plan latency while the NeRF trains.

Starts `evonerf serve` (cpu preset, shipped Rad-Net) on a free loopback port, then for 1 and for `--sessions`
concurrent sessions (one client thread each, background training on): each posts `--frames` frames of the
capture trajectory as fast as the service acknowledges them (PNG, as a camera gives them), then reads the plan
`--polls` times, 10 a second, while its NeRF trains (`plan`: the latest background plan, what a robot polls),
and asks for `--fresh` new plans (`plan?fresh=true`: heightmap + Rad-Net now). Bounded by `--max-s` per phase.
Prints one JSON object; with `--screenshot PNG` also a headless-browser screenshot of a session's page (after
`--train-s` more seconds of training alone), and with `--capture DIR` the frames are a rendered scene's views.

    .venv/bin/python -m bench.service [--sessions 4 --frames 52 --polls 100]
    .venv/bin/python -m bench.service --capture runs/scene --screenshot docs/service_page.png --train-s 120
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np


def _frames(n: int, config, capture: Path | None) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, int, int]:
    """`n` frames (image, T_world_cam), K, width, height: a capture folder's views in turn, or, without one, a
    smooth coloured pattern along the capture trajectory (ingestion does not look at the content)."""
    if capture is not None:
        import cv2

        from evonerf.camera import read_capture

        c = read_capture(capture)
        images = [cv2.cvtColor(cv2.imread(str(capture / f.file_path)), cv2.COLOR_BGR2RGB) for f in c.frames]
        frames = [(images[k % len(images)], c.frames[k % len(images)].T_world_cam) for k in range(n)]
        return frames, c.K, c.width, c.height
    from datasets.trajectory import capture_poses, intrinsics

    t = config.trajectory
    v, u = np.mgrid[0 : t.height_px, 0 : t.width_px] / max(t.width_px, t.height_px)
    poses = capture_poses(t)
    frames = []
    for k in range(n):
        phase = 0.3 * k
        image = np.stack([np.sin(9 * u + phase), np.cos(7 * v - phase), np.sin(5 * (u + v))], -1) * 0.4 + 0.5
        frames.append((image.astype(np.float32), poses[k % len(poses)]))
    return frames, intrinsics(t), t.width_px, t.height_px


def _percentiles(seconds: list[float]) -> dict:
    if not seconds:
        return {"n": 0}
    ms = 1e3 * np.asarray(seconds)
    return {
        "n": int(ms.size),
        "p50_ms": round(float(np.percentile(ms, 50)), 1),
        "p99_ms": round(float(np.percentile(ms, 99)), 1),
    }


def _run_session(url: str, config, args, out: dict) -> None:
    from evonerf.client import Client

    frames, K, width, height = _frames(args.frames, config, args.capture)
    session = Client(url).create_session(K, width, height)
    out["session"] = (session.id, session.key)
    start = time.perf_counter()
    for image, pose in frames:
        session.add_frame(image, pose)
        if time.perf_counter() - start > args.max_s:
            break
    out["frames"] = len(frames)
    out["ingest_s"] = time.perf_counter() - start
    polls, fresh, deadline = [], [], time.perf_counter() + args.max_s
    for _ in range(args.polls):
        t0 = time.perf_counter()
        session.plan()
        polls.append(time.perf_counter() - t0)
        time.sleep(max(0.0, 0.1 - polls[-1]))
        if time.perf_counter() > deadline:
            break
    for _ in range(args.fresh):
        t0 = time.perf_counter()
        session.plan(fresh=True)
        fresh.append(time.perf_counter() - t0)
    out["polls"], out["fresh"] = polls, fresh
    out["status"] = session.status()["status"]
    if not out.get("keep"):
        session.delete()  # the next phase measures its own sessions alone


def _phase(url: str, config, args, n_sessions: int, keep_first: bool) -> dict:
    results = [{"keep": k == 0 and keep_first} for k in range(n_sessions)]
    threads = [threading.Thread(target=_run_session, args=(url, config, args, r)) for r in results]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    frames = sum(r["frames"] for r in results)
    return dict(
        sessions=n_sessions,
        frames_per_s=round(frames / max(r["ingest_s"] for r in results), 1),
        plan=_percentiles([s for r in results for s in r["polls"]]),
        plan_fresh=_percentiles([s for r in results for s in r["fresh"]]),
        nerf_steps_per_s=round(sum(r["status"]["steps_per_s"] for r in results), 2),
        nerf_steps=[r["status"]["step"] for r in results],
        first_session=results[0]["session"],
    )


def screenshot(url: str, png: Path) -> None:
    """A headless Chromium's screenshot of `url` (chromium from the system's packages: `apt install chromium`)."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if browser is None:
        raise SystemExit("--screenshot needs a Chromium on PATH (apt install chromium)")
    png.parent.mkdir(parents=True, exist_ok=True)
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", f"--screenshot={png.resolve()}"]
    subprocess.run(command + ["--window-size=900,600", url], check=True, capture_output=True, timeout=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=4, help="concurrent sessions of the second phase")
    parser.add_argument("--frames", type=int, default=52, help="frames each session posts (the trajectory's 52)")
    parser.add_argument("--polls", type=int, default=100, help="plan reads per session while it trains")
    parser.add_argument("--fresh", type=int, default=5, help="fresh plans per session")
    parser.add_argument("--max-s", type=float, default=120.0, help="bound on each part of a phase, seconds")
    parser.add_argument("--capture", type=Path, help="post this capture folder's views (`evonerf scene render`)")
    parser.add_argument("--screenshot", type=Path, help="write a screenshot of the last phase's first session's page")
    parser.add_argument("--train-s", type=float, default=0.0, help="let that session train this long alone first")
    args = parser.parse_args()

    import configs
    from evonerf.config import Config
    from evonerf.declutter.remote import LocalService

    config = configs.resolve(Config, "cpu")
    with LocalService() as service:
        counts = sorted({1, args.sessions})
        phases = [_phase(service.url, config, args, n, args.screenshot is not None and n == counts[-1]) for n in counts]
        if args.screenshot is not None:
            from evonerf.client import Client

            session_id, key = phases[-1]["first_session"]
            time.sleep(args.train_s)
            Client(service.url).session(session_id, key).plan(fresh=True)
            screenshot(f"{service.url}/sessions/{session_id}/page?key={key}", args.screenshot)
    for phase in phases:
        phase.pop("first_session")
    print(json.dumps({"preset": "cpu", "phases": phases}, indent=1))


if __name__ == "__main__":
    main()
