"""The 6-DoF scorer: a small PointNet over a candidate's points in the gripper frame (PointNetGPD's idea).

Shared per-point layers lift each point (position over the context radius, normal) to `hidden[-1]` features, a
max-pool makes them one order-free vector, and a head reads it with the jaw width to a success logit. The grasp
frame fixes the orientation, so the net needs no rotation invariance; a parallel jaw is the same grasp turned
by π about its approach, which training teaches by flipping x and y at random.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

import configs
from configs import InputError
from sixdof.config import SixDofConfig

__all__ = ["SixDofNet", "CHECKPOINT_VERSION", "SHIPPED_CHECKPOINT", "checkpoint_payload", "save", "load"]

CHECKPOINT_VERSION = 1
SHIPPED_CHECKPOINT = Path(__file__).parent / "checkpoints" / "sixdof_cpu.ckpt"
_WIDTH_SCALE_M = 0.05
"""widths enter the head over this (the default stroke), so the input is of order one"""


class SixDofNet(nn.Module):
    """Success logits of candidates from their context points (`sixdof.candidates.context_points`)."""

    def __init__(self, config: SixDofConfig):
        super().__init__()
        self.config = config
        layers, width = [], 6
        for out in config.hidden:
            layers += [nn.Conv1d(width, out, 1), nn.BatchNorm1d(out), nn.ReLU()]
            width = out
        self.points = nn.Sequential(*layers)
        self.head = nn.Sequential(
            nn.Linear(width + 1, config.head), nn.BatchNorm1d(config.head), nn.ReLU(), nn.Linear(config.head, 1)
        )

    def forward(self, context: torch.Tensor, widths_m: torch.Tensor) -> torch.Tensor:
        """(B,) logits of (B, P, 6) context points and (B,) contact widths in metres."""
        if context.ndim != 3 or context.shape[-1] != 6 or widths_m.shape != context.shape[:1]:
            raise InputError(f"SixDofNet needs (B, P, 6) points and (B,) widths, got {tuple(context.shape)}")
        features = self.points(context.transpose(1, 2)).amax(dim=2)
        return self.head(torch.cat([features, widths_m[:, None] / _WIDTH_SCALE_M], dim=1))[:, 0]


def checkpoint_payload(config: SixDofConfig) -> dict[str, Any]:
    """The `sixdof` entry of a checkpoint: what rebuilds the net, as plain data."""
    return {"version": CHECKPOINT_VERSION, "config": configs.to_dict(config)}


def save(net: SixDofNet, path: str | Path) -> Path:
    """Write a plain checkpoint (atomically) that `load` reads."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"sixdof": checkpoint_payload(net.config), "state_dict": net.state_dict()}, tmp)
    tmp.replace(path)
    return path


def load(checkpoint: str | Path | None = None, map_location: str | torch.device = "cpu") -> SixDofNet:
    """Rebuild a `SixDofNet` from a checkpoint (plain or Lightning; default the shipped one), in eval mode."""
    path = Path(checkpoint) if checkpoint else SHIPPED_CHECKPOINT
    if not path.is_file():
        raise InputError(f"6-DoF checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch raises many types for a damaged file
        raise InputError(f"{path} cannot be read as a torch checkpoint ({type(error).__name__})") from None
    meta = data.get("sixdof") if isinstance(data, dict) else None
    if not isinstance(meta, dict) or "state_dict" not in data:
        raise InputError(f"{path} is not a 6-DoF detector checkpoint (no 'sixdof' entry or no 'state_dict')")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise InputError(
            f"{path} has 6-DoF checkpoint version {meta.get('version')!r}; this code reads {CHECKPOINT_VERSION}"
        )
    net = SixDofNet(configs.from_dict(SixDofConfig, meta.get("config") or {}))
    state = data["state_dict"]
    if any(k.startswith("net.") for k in state):
        state = {k[4:]: v for k, v in state.items() if k.startswith("net.")}
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise InputError(
            f"{path}: weights do not match its architecture config ({str(error).splitlines()[0]})"
        ) from None
    return net.to(map_location).eval()
