"""`RadNet`: the location and rotation nets together, their checkpoints, and their plain-torch export.

A checkpoint is a dict with `radnet: {version, config}` (the architecture, plain data) and `state_dict`;
Lightning checkpoints written by `train` carry the same `radnet` entry and `net.`-prefixed weights, and
load here without Lightning. e2cnn's cached filters (`filter`, `expanded_bias`) are never stored: they are
recomputed from the trainable weights.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import torch
from torch import nn

import configs
from configs import InputError
from radnet.config import RadNetConfig
from radnet.layers import export_module
from radnet.location import LocationNet
from radnet.rotation import RotationNet

__all__ = ["RadNet", "CHECKPOINT_VERSION", "SHIPPED_CHECKPOINT", "checkpoint_payload", "weights_state", "save", "load"]

CHECKPOINT_VERSION = 2

SHIPPED_CHECKPOINT = Path(__file__).parent / "checkpoints" / "radnet_cpu.ckpt"
"""The trained Rad-Net that ships in the package (`radnet.load()`); its model card is beside it."""
"""Version of the `radnet` entry of a checkpoint; bumped when its meaning changes (2: blur-pooled, disc-cut
rotation net)."""

_CACHED = ("filter", "expanded_bias")


class RadNet(nn.Module):
    """Both nets of Rad-Net. `RadNet()` builds the default architecture.

    Args:
        config: the architecture (`RadNetConfig()` if None).
    """

    def __init__(self, config: RadNetConfig | None = None):
        super().__init__()
        self.config = config if config is not None else RadNetConfig()
        self.location_net = LocationNet(self.config)
        self.rotation_net = RotationNet(self.config)
        self.exported = False
        self.calibration = (1.0, 0.0)
        """(scale, bias) of the confidence: sigmoid(scale · logit + bias), fitted on validation scenes by `train`
        (Platt scaling); the identity until then"""

    @property
    def bins(self) -> int:
        """Number of rotation bins over [0, π)."""
        return self.rotation_net.bins

    @property
    def multiple_px(self) -> int:
        """Heightmap sides must be a multiple of this."""
        return self.location_net.multiple_px

    def location(self, heightmaps: torch.Tensor) -> torch.Tensor:
        """Grasp-success logits per pixel (sigmoid gives the probability).

        Args:
            heightmaps: (B, 1, H, W) float32, height above the table in metres, NaN already filled
                (`radnet.fill_heightmap`); H and W multiples of `multiple_px`.

        Returns:
            (B, 1, H, W) float32 logits.
        """
        _check_images(heightmaps, "heightmaps", self.multiple_px)
        return self.location_net(heightmaps / self.config.height_scale_m)

    def confidence(self, logits: torch.Tensor) -> torch.Tensor:
        """Calibrated success probability of location logits (scale ≥ 0: never reverses their order; rank by the
        logits, which a scale of 0 — logits without signal on validation — flattens to one value)."""
        scale, bias = self.calibration
        return torch.sigmoid(logits * scale + bias)

    def rotation(self, patches: torch.Tensor) -> torch.Tensor:
        """Grasp-success logits per angle bin k·π/bins at each patch centre.

        Args:
            patches: (B, 1, P, P) float32 heights in metres, NaN filled (`radnet.extract_patches`).

        Returns:
            (B, bins) float32 logits.
        """
        return self.rotation_heads(patches)[0]

    @property
    def has_geometry(self) -> bool:
        """Whether the rotation net also predicts each bin's pad height and width (`RadNetConfig.grasp_geometry`)."""
        return self.config.grasp_geometry

    def rotation_heads(self, patches: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The rotation net's logits and, with `grasp_geometry`, each bin's grasp geometry, in one pass.

        Args:
            patches: (B, 1, P, P) float32 heights in metres, NaN filled (`radnet.extract_patches`).

        Returns:
            (B, bins) float32 logits; (B, 2, bins) float32 pad height above the table and width between the pads,
            metres, the grasp at that bin's angle would take (None without `grasp_geometry`). The net regresses the
            height below the top at the patch's centre, where it starts: a rim pinch sits a little under the rim.
        """
        _check_images(patches, "patches", 1)
        logits, geometry = self.rotation_net(patches / self.config.height_scale_m)
        if geometry is None:
            return logits, None
        geometry = geometry * self.config.height_scale_m
        return logits, torch.stack([geometry[:, 0] + _centre_height(patches)[:, None], geometry[:, 1]], dim=1)

    def export(self) -> "RadNet":
        """A copy built of plain torch layers (Conv2d, BatchNorm2d, ...), in eval mode, for fast inference.

        It computes the same outputs as this net in eval mode; this net is put in eval mode.
        """
        self.eval()
        out = copy.copy(self)
        out._modules = {
            "location_net": export_module(self.location_net),
            "rotation_net": export_module(self.rotation_net),
        }
        out.location_net.equivariant = False
        out.rotation_net.equivariant = False
        out.exported = True
        return out.eval()


def _centre_height(patches: torch.Tensor) -> torch.Tensor:
    """(B,) the top at each patch's centre: the highest of its central 2×2 pixels (even sides; the grasp pixel is one)
    or its central pixel, the same after any turn by 90°; a thin wall's top, not the floor beside it."""
    P = patches.shape[-1]
    lo, hi = (P // 2 - 1, P // 2 + 1) if P % 2 == 0 else (P // 2, P // 2 + 1)
    return patches[:, 0, lo:hi, lo:hi].amax(dim=(1, 2))


def _check_images(x: torch.Tensor, name: str, multiple: int) -> None:
    if not isinstance(x, torch.Tensor) or x.ndim != 4 or x.shape[1] != 1:
        shape = tuple(x.shape) if hasattr(x, "shape") else type(x).__name__
        raise InputError(f"{name} must be a (B, 1, H, W) tensor, got {shape}")
    if x.shape[-1] % multiple or x.shape[-2] % multiple:
        raise InputError(f"{name} of size {tuple(x.shape[-2:])} must have sides that are multiples of {multiple}")


def weights_state(net: nn.Module, prefix: str = "") -> dict[str, torch.Tensor]:
    """`net.state_dict()` without e2cnn's cached filters, which differ between train and eval mode."""
    return {k: v for k, v in net.state_dict(prefix=prefix).items() if k.rsplit(".", 1)[-1] not in _CACHED}


def checkpoint_payload(config: RadNetConfig, calibration: tuple[float, float] = (1.0, 0.0)) -> dict[str, Any]:
    """The `radnet` entry of a checkpoint: the architecture and the confidence calibration, as plain data."""
    scale, bias = calibration
    return {"version": CHECKPOINT_VERSION, "config": configs.to_dict(config), "calibration": [scale, bias]}


def save(net: RadNet, path: str | Path) -> Path:
    """Write a plain Rad-Net checkpoint (atomically) that `load` reads."""
    if net.exported:
        raise ValueError("save the equivariant RadNet, not its export()")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    payload = checkpoint_payload(net.config, net.calibration)
    torch.save({"radnet": payload, "state_dict": weights_state(net)}, tmp)
    tmp.replace(path)
    return path


def load(checkpoint: str | Path | dict | None = None, map_location: str | torch.device = "cpu") -> RadNet:
    """Rebuild a `RadNet` from a checkpoint file (plain or Lightning) or its loaded dict; in eval mode.

    With no checkpoint, the shipped one (`SHIPPED_CHECKPOINT`, see `radnet/checkpoints/MODEL_CARD.md`).

    Raises:
        InputError: the file is missing or unreadable, is not a Rad-Net checkpoint, has an unknown version,
            or its weights do not fit the architecture it declares.
    """
    if checkpoint is None:
        if not SHIPPED_CHECKPOINT.is_file():
            raise InputError(f"no checkpoint given and the shipped one ({SHIPPED_CHECKPOINT}) is not installed")
        checkpoint = SHIPPED_CHECKPOINT
    name = str(checkpoint) if not isinstance(checkpoint, dict) else "checkpoint"
    if not isinstance(checkpoint, dict):
        path = Path(checkpoint)
        if not path.is_file():
            raise InputError(f"checkpoint {path} does not exist")
        try:
            checkpoint = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as error:  # torch raises many types for a corrupt file
            # torch's own text is advice about weights_only, which a damaged file does not need
            raise InputError(
                f"checkpoint {path} cannot be read as a torch checkpoint ({type(error).__name__}): it is damaged, "
                "truncated or another kind of file"
            ) from None
    if not isinstance(checkpoint, dict) or "radnet" not in checkpoint or "state_dict" not in checkpoint:
        raise InputError(f"{name} is not a Rad-Net checkpoint (no 'radnet' architecture entry or no 'state_dict')")
    meta = checkpoint["radnet"]
    if not isinstance(meta, dict) or meta.get("version") != CHECKPOINT_VERSION:
        version = meta.get("version") if isinstance(meta, dict) else None
        raise InputError(f"{name} has Rad-Net checkpoint version {version!r}; this code reads {CHECKPOINT_VERSION}")
    stored = {"grasp_geometry": False, **(meta.get("config") or {})}  # checkpoints older than the head have none
    try:
        config = configs.from_dict(RadNetConfig, stored)
    except configs.ConfigError as error:
        raise InputError(f"{name}: its architecture config is not usable ({error})") from None
    state = checkpoint["state_dict"]
    if any(k.startswith("net.") for k in state):
        state = {k[4:]: v for k, v in state.items() if k.startswith("net.")}
    state = {k: v for k, v in state.items() if k.rsplit(".", 1)[-1] not in _CACHED}
    try:
        net = RadNet(config)
    except (ValueError, AssertionError) as error:
        raise InputError(f"{name}: its architecture config {dataclasses.asdict(config)} is invalid ({error})") from None
    calibration = meta.get("calibration", (1.0, 0.0))
    if not (isinstance(calibration, (list, tuple)) and len(calibration) == 2 and float(calibration[0]) >= 0):
        raise InputError(f"{name}: its confidence calibration {calibration!r} is not [scale >= 0, bias]")
    net.calibration = (float(calibration[0]), float(calibration[1]))
    net.train()  # drop cached filters so the keys match the stored weights
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).strip().splitlines()
        detail = " ".join(line.strip() for line in first[:3])
        raise InputError(f"{name}: weights do not match its architecture config ({detail})") from None
    return net.to(map_location).eval()
