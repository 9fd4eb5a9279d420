"""The DSAE objective (Finn et al. 2016, Eq. in Sec. IV-A):
L_DSAE = sum_t ||I_downsamp,t - h_dec(f_t)||^2 + g_slow(f_t),
g_slow(f_t) = ||(f_{t+1} - f_t) - (f_t - f_{t-1})||^2, on consecutive frames of one episode only."""

from __future__ import annotations

import torch


def slowness_triplets(episode_index: torch.Tensor, frame_index: torch.Tensor) -> torch.Tensor:
    """Boolean mask (N,) over rows t: rows t-1, t, t+1 are consecutive frames of one episode.

    Rows are in the given order; the first and last rows are never centres.
    """
    n = episode_index.shape[0]
    mask = torch.zeros(n, dtype=torch.bool)
    if n < 3:
        return mask
    same = (episode_index[:-2] == episode_index[1:-1]) & (episode_index[1:-1] == episode_index[2:])
    step = ((frame_index[1:-1] - frame_index[:-2]) == 1) & ((frame_index[2:] - frame_index[1:-1]) == 1)
    mask[1:-1] = same & step
    return mask


def g_slow(points: torch.Tensor, episode_index: torch.Tensor, frame_index: torch.Tensor) -> torch.Tensor:
    """Per-triplet smoothness penalty ||(f_{t+1}-f_t) - (f_t-f_{t-1})||^2 for every valid centre t.

    ``points`` (N, D) (or (N,K,2)); returns a 1-d tensor with one value per valid triplet (empty when
    none), so no term ever spans two episodes or a gap in frame indices.
    """
    f = points.reshape(points.shape[0], -1)
    centres = slowness_triplets(episode_index, frame_index).nonzero().squeeze(1)
    accel = f[centres + 1] - 2.0 * f[centres] + f[centres - 1]
    return (accel**2).sum(dim=1)


def reconstruction_error(reconstruction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-frame ||I_downsamp - h_dec(f)||^2 (sum over pixels), shape (N,)."""
    return ((reconstruction - target) ** 2).flatten(1).sum(dim=1)
