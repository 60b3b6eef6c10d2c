"""Pinhole cameras in the OpenCV convention (x right, y down, z forward) and the captured-scene format.

A captured scene is a folder with `transforms.json` in the Instant-NGP / nerfstudio layout (OpenGL
camera axes on disk, converted on read and write), `images/*.png` and, where ground truth exists,
`depth/*.npy` (z-depth, metres, NaN = no surface) and `masks/*.png` (object id per pixel).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from configs import InputError, atomic_write

__all__ = ["Camera", "Frame", "Capture", "OPENGL_FROM_OPENCV", "look_at", "read_capture", "write_capture"]

OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiplying a camera-to-world pose by this flips OpenCV axes to OpenGL ones (and back)."""


@dataclass
class Camera:
    """A pinhole camera: intrinsics `K` (3, 3), pose `T_world_cam` (4, 4), image `width` × `height`."""

    K: np.ndarray
    T_world_cam: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64)
        self.T_world_cam = np.asarray(self.T_world_cam, dtype=np.float64)
        if self.K.shape != (3, 3) or self.T_world_cam.shape != (4, 4):
            raise InputError(
                f"camera needs K (3, 3) and T_world_cam (4, 4), got {self.K.shape} and {self.T_world_cam.shape}"
            )
        if not (np.isfinite(self.K).all() and np.isfinite(self.T_world_cam).all()):
            raise InputError("camera intrinsics or pose contain NaN or inf")
        R = self.T_world_cam[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise InputError("camera pose rotation is not a rotation matrix")

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Rays through every pixel centre, row-major.

        Returns:
            origins: (H*W, 3) float64, world frame.
            directions: (H*W, 3) float64, world frame, unit length.
        """
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        return self.rays(u.ravel() + 0.5, v.ravel() + 0.5)

    def rays(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame rays through continuous pixel coordinates (pixel centres at +0.5)."""
        x = (np.asarray(u, dtype=np.float64) - self.K[0, 2]) / self.K[0, 0]
        y = (np.asarray(v, dtype=np.float64) - self.K[1, 2]) / self.K[1, 1]
        d_cam = np.stack([x, y, np.ones_like(x)], axis=-1)
        d_world = d_cam @ self.T_world_cam[:3, :3].T
        d_world /= np.linalg.norm(d_world, axis=-1, keepdims=True)
        origins = np.broadcast_to(self.T_world_cam[:3, 3], d_world.shape).copy()
        return origins, d_world

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and z-depth (N,) of world points (N, 3)."""
        T_cam_world = np.linalg.inv(self.T_world_cam)
        p = np.asarray(points_world) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        uv = p @ self.K.T
        return uv[:, :2] / uv[:, 2:3], p[:, 2]

    def z_depth_of_ray_distance(self, distance: np.ndarray) -> np.ndarray:
        """Convert distance along each pixel's ray (H, W) into z-depth (H, W)."""
        _, d_world = self.pixel_rays()
        cos = (d_world @ self.T_world_cam[:3, 2]).reshape(self.height, self.width)
        return np.asarray(distance) * cos


def look_at(eye: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """`T_world_cam` (OpenCV axes) of a camera at `eye` looking at `target`, image up towards `up`.

    Straight above or below the target (`up` parallel to the view), the image top points along +x.
    """
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    if abs(float(np.dot(z, up))) > 0.9999:
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass
class Frame:
    """One captured view: where its image is and where the camera was."""

    file_path: str
    """image path relative to the capture folder"""
    T_world_cam: np.ndarray
    depth_path: str | None = None
    mask_path: str | None = None
    extra: dict = field(default_factory=dict)
    """further per-frame fields, kept through a read → write round trip"""


@dataclass
class Capture:
    """The contents of `transforms.json`: shared intrinsics and the frames."""

    K: np.ndarray
    width: int
    height: int
    frames: list[Frame]

    def camera(self, i: int) -> Camera:
        return Camera(self.K, self.frames[i].T_world_cam, self.width, self.height)

    def true_camera(self, i: int) -> Camera:
        """Frame i's camera at the pose its image was really taken from, where the capture records one
        (`T_world_cam_true`: simulation adds pose noise to the renders), else at the recorded pose."""
        true_pose = self.frames[i].extra.get("T_world_cam_true")
        if true_pose is None:
            return self.camera(i)
        return Camera(self.K, np.asarray(true_pose, dtype=np.float64) @ OPENGL_FROM_OPENCV, self.width, self.height)


def write_capture(folder: str | Path, capture: Capture) -> Path:
    """Write `transforms.json` (poses as OpenGL camera-to-world, as Instant-NGP expects)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    K = capture.K
    frames = []
    for frame in capture.frames:
        record = dict(frame.extra)
        record["file_path"] = frame.file_path
        record["transform_matrix"] = (np.asarray(frame.T_world_cam) @ OPENGL_FROM_OPENCV).tolist()
        if frame.depth_path:
            record["depth_file_path"] = frame.depth_path
        if frame.mask_path:
            record["mask_path"] = frame.mask_path
        frames.append(record)
    data = {
        "fl_x": float(K[0, 0]),
        "fl_y": float(K[1, 1]),
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "w": int(capture.width),
        "h": int(capture.height),
        "camera_model": "OPENCV",
        "frames": frames,
    }
    path = folder / "transforms.json"
    atomic_write(path, json.dumps(data, indent=1))
    return path


DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
"""nerfstudio's distortion coefficients; a capture with any of them non-zero is refused (pinhole cameras only)"""


def _image_size(folder: Path, file_path: str, transforms: Path) -> tuple[int, int]:
    """(width, height) of a frame's image, for layouts whose transforms.json does not give them."""
    import cv2

    image = folder / file_path
    candidates = [image] if image.suffix else [image.with_suffix(s) for s in (".png", ".jpg", ".jpeg")]
    for candidate in candidates:
        read = cv2.imread(str(candidate), cv2.IMREAD_UNCHANGED) if candidate.is_file() else None
        if read is not None:
            return int(read.shape[1]), int(read.shape[0])
    raise InputError(f"{transforms}: no 'w' and 'h', and the first image {image} cannot be read to find them")


def read_capture(folder: str | Path) -> Capture:
    """Read a captured-scene folder's `transforms.json` (ours, Instant-NGP's or nerfstudio's).

    Raises:
        InputError: naming the file and the field, for a missing file, field or a non-finite pose.
    """
    folder = Path(folder)
    path = folder / "transforms.json"
    if not path.is_file():
        raise InputError(f"{folder}: no transforms.json (not a captured-scene folder)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise InputError(f"{path}: not valid JSON ({error})") from None
    frames_data = data.get("frames") or []
    if not frames_data:
        raise InputError(f"{path}: has no frames")
    first = frames_data[0]

    def intrinsic(key: str):
        value = data.get(key, first.get(key))
        if value is None:
            raise InputError(f"{path}: missing '{key}'")
        return float(value)

    for i, record in enumerate(frames_data):
        if "file_path" not in record:
            raise InputError(f"{path}: frame {i} has no 'file_path' (the image it was taken as)")
    if any(key not in data and key not in first for key in ("w", "h")):  # the NeRF synthetic layout omits them
        width, height = _image_size(folder, first["file_path"], path)
    else:
        width, height = int(intrinsic("w")), int(intrinsic("h"))
    distortion = {k: float(data.get(k, first.get(k, 0.0)) or 0.0) for k in DISTORTION_KEYS}
    if any(distortion.values()):
        listed = ", ".join(f"{k}={v:g}" for k, v in distortion.items() if v)
        raise InputError(
            f"{path}: lens distortion ({listed}) is not modelled: undistort the images first "
            "(e.g. cv2.undistort) and write transforms.json with the undistorted intrinsics"
        )
    if "fl_x" in data or "fl_x" in first:
        fx = intrinsic("fl_x")
        fy = float(data.get("fl_y", first.get("fl_y", fx)))
    elif "camera_angle_x" in data:  # the original NeRF synthetic layout
        fx = fy = 0.5 * width / np.tan(0.5 * float(data["camera_angle_x"]))
    else:
        raise InputError(f"{path}: missing 'fl_x' (or 'camera_angle_x')")
    cx = float(data.get("cx", width / 2))
    cy = float(data.get("cy", height / 2))
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    frames = []
    for i, record in enumerate(frames_data):
        T = np.asarray(record.get("transform_matrix"), dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InputError(f"{path}: frame {i} has a missing or non-finite transform_matrix")
        extra = {
            k: v
            for k, v in record.items()
            if k not in ("file_path", "transform_matrix", "depth_file_path", "mask_path")
        }
        frames.append(
            Frame(
                record["file_path"],
                T @ OPENGL_FROM_OPENCV,
                record.get("depth_file_path"),
                record.get("mask_path"),
                extra,
            )
        )
    return Capture(K, width, height, frames)
