"""Frame preparation shared by training, dataset extraction and live tracking: the same resize and
scaling everywhere, so the cost sees the same features at train and test time."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

#: ITU-R BT.601 luma weights for the grayscale reconstruction target.
LUMA = (0.299, 0.587, 0.114)


def prepare_frames(frames: np.ndarray, image_size: tuple[int, int]) -> torch.Tensor:
    """uint8 frames (N,H,W,3) -> uint8 tensor (N,3,h,w) at ``image_size`` (antialiased bilinear resize,
    rounded back to uint8 so that stored and live frames are treated identically)."""
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"expected uint8 frames (N,H,W,3), got {arr.dtype} {arr.shape}")
    x = torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2)
    if tuple(x.shape[-2:]) == tuple(image_size):
        return x.contiguous()
    y = F.interpolate(x.float(), size=tuple(image_size), mode="bilinear", antialias=True, align_corners=False)
    return y.round().clamp(0, 255).to(torch.uint8)


def to_input(prepared: torch.Tensor) -> torch.Tensor:
    """uint8 (N,3,h,w) -> float32 in [0, 1], the encoder's input."""
    return prepared.to(torch.float32) / 255.0


def reconstruction_target(prepared: torch.Tensor, decoder_size: tuple[int, int]) -> torch.Tensor:
    """I_downsamp: grayscale of the prepared frames, area-downsampled to the decoder size, (N,dh,dw) in [0,1]."""
    rgb = to_input(prepared)
    w = torch.tensor(LUMA, dtype=rgb.dtype).view(1, 3, 1, 1)
    gray = (rgb * w).sum(dim=1, keepdim=True)
    return F.interpolate(gray, size=tuple(decoder_size), mode="area").squeeze(1)
