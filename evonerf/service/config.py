"""The `service` config section: how `evonerf serve` trains, plans, checkpoints and what it accepts.

Free of heavy imports so `evonerf.config` stays cheap to import.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ServiceConfig"]


@dataclass
class ServiceConfig:
    """The decluttering service (`evonerf serve`)."""

    train_chunk_steps: int = 4
    """NeRF steps the background trainer takes on one session before it lets a request or another session in —
    our choice (about 0.3 s of the cpu preset on 2 cores)"""
    plan_every_steps: int = 50
    """the background trainer refreshes a session's plan (heightmap + Rad-Net) every this many steps — our choice
    (a robot reading the plan gets one at most this many steps old at once; `fresh=true` waits for a new one)"""
    checkpoint_every_s: float = 30.0
    """seconds between two checkpoints of a session's NeRF (frames and outcomes are on disk before they are
    acknowledged; a restart replays those newer than the checkpoint) — our choice"""
    max_upload_bytes: int = 32 * 2**20
    """largest request body accepted, bytes — our choice (32 MiB: a 1920×1080 float32 frame in base64 is 33 MB)"""
    max_sessions: int = 8
    """sessions the service holds at once (each holds a NeRF in memory) — our choice"""
    change_frames: int = 4
    """after an outcome that names no changed region, change detection (`evonerf.nerf.evolve.detect_changes`)
    runs on this many new frames before the NeRF trains on them — 4, as declutter.early_stop_every"""
    footprint_min_height_m: float = 0.005
    """where the robot names no changed region, the removed object is the connected part of the plan's heightmap
    higher than this under the grasp, metres — 0.005, as predict.object_min_height_m"""
