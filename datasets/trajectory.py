"""Capture trajectories of the wrist camera, and the pose noise of a real arm.

Two presets: Evo-NeRF A.2's three sweeps about the workspace centre (52 views recorded on the real
robot) and RGBGrasp's 90° arc in the table plane with fewer than 10 views. Two
kinds of noise, kept apart: viewpoint randomisation (recorded with the view) and pose error (not
recorded: where the camera really was differs from where the robot believes it was).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from configs import InputError
from evonerf.camera import look_at

__all__ = ["TrajectoryConfig", "capture_poses", "view_poses", "intrinsics"]


@dataclass
class TrajectoryConfig:
    """Where the wrist camera goes and what it sees."""

    kind: Literal["evonerf", "rgbgrasp"] = "evonerf"
    """evonerf: 3 sweeps of Evo-NeRF A.2; rgbgrasp: RGBGrasp's 90° arc in the table plane"""
    n_views: int = 52
    """views along the trajectory — 52 recorded on the real robot, Evo-NeRF B"""
    radius_m: float = 0.55
    """camera distance from the workspace centre, metres — our choice: the ±0.2 m workspace fills the view"""
    theta_start_deg: float = -85.0
    """azimuth where a sweep starts, degrees, 0 = robot's side (−x) — −85°, Evo-NeRF A.2 (sign lost in the text)"""
    theta_end_deg: float = 75.0
    """azimuth at the end of a sweep, degrees — 75°, Evo-NeRF A.2"""
    phi_start_deg: float = 15.0
    """elevation above the table at the start of each sweep, degrees — 15°, Evo-NeRF A.2"""
    phi_end_deg: float = 50.0
    """elevation at the end of each sweep, degrees — 50°, Evo-NeRF A.2"""
    n_sweeps: int = 3
    """sweeps about the z axis, alternating direction — 3, Evo-NeRF A.2"""
    arc_views: int = 8
    """views on the RGBGrasp arc — fewer than 10, RGBGrasp"""
    arc_span_deg: float = 90.0
    """azimuth range of the RGBGrasp arc, centred on the robot's side, degrees — 90°, RGBGrasp ("a 90° arc
    trajectory in the table plane", its 90° view range)"""
    arc_elevation_deg: float = 45.0
    """elevation of the RGBGrasp arc above the table, degrees — our choice (RGBGrasp gives none): high enough
    that every view looks down into the workspace, as Evo-NeRF A.2's sweeps end at 50°"""
    width_px: int = 160
    """image width, pixels — 1280 on the real robot (Evo-NeRF A.2); 320 in the cpu preset"""
    height_px: int = 90
    """image height, pixels — 720 on the real robot (Evo-NeRF A.2); 180 in the cpu preset"""
    fov_x_deg: float = 69.0
    """horizontal field of view, degrees — 69°, a RealSense D415-class colour camera (our choice)"""
    jitter_translation_m: float = 0.005
    """viewpoint randomisation: each view moves uniformly within ± this on each axis, metres, and the move is
    recorded (the NeRF knows it) — ±5 mm, Evo-NeRF B"""
    jitter_rotation_deg: float = 5.0
    """viewpoint randomisation: each view turns uniformly within ± this about each axis, degrees, recorded
    — ±5°, Evo-NeRF B"""
    pose_error_translation_m: float = 0.001
    """pose error: the camera really stands up to ± this off its recorded pose on each axis, metres, unknown to
    the NeRF (extrinsic refinement absorbs it) — ±1 mm, our choice: eye-in-hand calibration residuals of about
    a millimetre on a repeatable arm"""
    pose_error_rotation_deg: float = 0.2
    """pose error: the camera is really turned up to ± this about each axis off its recorded pose, degrees,
    unknown to the NeRF — ±0.2°, our choice: eye-in-hand calibration residuals are well under a degree"""


def intrinsics(config: TrajectoryConfig) -> np.ndarray:
    """K (3, 3) for the configured image size and field of view, principal point at the centre."""
    f = 0.5 * config.width_px / math.tan(math.radians(config.fov_x_deg) / 2)
    return np.array([[f, 0, config.width_px / 2], [0, f, config.height_px / 2], [0, 0, 1]], dtype=np.float64)


def _on_sphere(radius: float, theta_deg: np.ndarray, phi_deg: np.ndarray) -> np.ndarray:
    theta, phi = np.radians(theta_deg), np.radians(phi_deg)
    return np.stack(
        [-radius * np.cos(phi) * np.cos(theta), radius * np.cos(phi) * np.sin(theta), radius * np.sin(phi)], -1
    )


def capture_poses(config: TrajectoryConfig) -> list[np.ndarray]:
    """Clean `T_world_cam` poses along the configured trajectory, each looking at the workspace centre."""
    if config.kind == "evonerf":
        if config.n_views < config.n_sweeps or config.n_sweeps < 1:
            raise InputError(f"trajectory.n_views ({config.n_views}) must be at least n_sweeps ({config.n_sweeps})")
        # Spread the views over the sweeps as evenly as counts allow.
        counts = np.diff(np.linspace(0, config.n_views, config.n_sweeps + 1).round().astype(int))
        eyes = []
        for sweep, count in enumerate(counts):
            s = np.linspace(0.0, 1.0, count)
            theta = config.theta_start_deg + (config.theta_end_deg - config.theta_start_deg) * s
            if sweep % 2 == 1:
                theta = theta[::-1]  # the arm sweeps back and forth
            phi = config.phi_start_deg + (config.phi_end_deg - config.phi_start_deg) * s
            eyes.append(_on_sphere(config.radius_m, theta, phi))
        eyes = np.concatenate(eyes)
    else:
        if config.arc_views < 2:
            raise InputError(f"trajectory.arc_views must be at least 2, got {config.arc_views}")
        theta = np.linspace(-0.5, 0.5, config.arc_views) * config.arc_span_deg
        eyes = _on_sphere(config.radius_m, theta, np.full_like(theta, config.arc_elevation_deg))
    return [look_at(eye, np.zeros(3)) for eye in eyes]


def _perturb(T_world_cam: np.ndarray, translation_m: float, rotation_deg: float, rng: np.random.Generator):
    """A copy of the pose turned about its own centre and moved, each by uniform noise within ±."""
    T = np.array(T_world_cam, dtype=np.float64)
    rotvec = np.radians(rng.uniform(-rotation_deg, rotation_deg, size=3))
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix() @ T[:3, :3]
    T[:3, 3] += rng.uniform(-translation_m, translation_m, size=3)
    return T


def view_poses(T_planned: np.ndarray, config: TrajectoryConfig, rng: np.random.Generator):
    """(recorded, true) `T_world_cam` of one view: the planned pose with its viewpoint randomised (recorded,
    as Evo-NeRF B's renderer knew its poses), then the pose error of a calibrated arm (not recorded)."""
    recorded = _perturb(T_planned, config.jitter_translation_m, config.jitter_rotation_deg, rng)
    true = _perturb(recorded, config.pose_error_translation_m, config.pose_error_rotation_deg, rng)
    return recorded, true
