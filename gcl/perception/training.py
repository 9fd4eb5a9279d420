"""Training of the deep spatial autoencoder on the frames of a set of episodes (Finn et al. 2016,
Sec. IV-A): minibatches of short windows of consecutive frames, so that g_slow sees f_{t-1}, f_t,
f_{t+1} of one episode, and Adam on L_DSAE."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from gcl.optim import Adam
from gcl.perception.frames import prepare_frames, reconstruction_target, to_input
from gcl.perception.losses import g_slow, reconstruction_error
from gcl.perception.model import SpatialAutoencoder
from gcl.perception.settings import AutoencoderSettings, AutoencoderTraining


@dataclass
class TrainingHistory:
    """Per-epoch means: reconstruction error per frame, g_slow per triplet, and the total loss, on
    the training frames; the same three on the held-out frames (empty without any), measured after
    each epoch with the encoder in eval mode."""

    reconstruction: list[float] = field(default_factory=list)
    slowness: list[float] = field(default_factory=list)
    loss: list[float] = field(default_factory=list)
    validation_reconstruction: list[float] = field(default_factory=list)
    validation_slowness: list[float] = field(default_factory=list)
    validation_loss: list[float] = field(default_factory=list)
    validation_frames: int = 0

    def to_json(self) -> dict[str, list[float] | int]:
        return {"reconstruction": self.reconstruction, "slowness": self.slowness, "loss": self.loss,
                "validation_reconstruction": self.validation_reconstruction,
                "validation_slowness": self.validation_slowness, "validation_loss": self.validation_loss,
                "validation_frames": self.validation_frames}


@dataclass(frozen=True)
class FrameSet:
    """All frames of the episodes, prepared once: uint8 images, targets and row indices."""

    images: torch.Tensor  # (N,3,h,w) uint8
    targets: torch.Tensor  # (N,dh,dw) float32
    episode_index: torch.Tensor  # (N,) int64, position of the episode in the input list
    frame_index: torch.Tensor  # (N,) int64
    lengths: tuple[int, ...]


@contextlib.contextmanager
def deterministic(seed: int) -> Iterator[None]:
    """Seeded torch RNG and deterministic algorithms inside the block; the caller's state is restored."""
    previous = torch.are_deterministic_algorithms_enabled()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.use_deterministic_algorithms(True)
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(previous)


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one intra-op thread inside the block; the caller's thread count is restored.

    With several threads, torch's CPU kernels (convolution and batch-norm backward, sum reductions)
    split their reductions by thread and so round differently: the trained autoencoder, and on
    reach_visual whether a kept point tracks the target disk, then depended on the machine's core
    count. One thread makes training bit-identical whatever ``torch.get_num_threads()`` is. The
    setting is process-wide, so do not train concurrently with other torch work in other threads.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def prepare_frame_set(frames_per_episode: Sequence[np.ndarray], settings: AutoencoderSettings) -> FrameSet:
    """Resize every episode's frames to the encoder input and compute the decoder targets."""
    images, targets, eps, idx, lengths = [], [], [], [], []
    for e, frames in enumerate(frames_per_episode):
        prepared = prepare_frames(frames, settings.image_size)
        images.append(prepared)
        targets.append(reconstruction_target(prepared, settings.resolved_decoder_size()))
        eps.append(torch.full((len(prepared),), e, dtype=torch.int64))
        idx.append(torch.arange(len(prepared), dtype=torch.int64))
        lengths.append(len(prepared))
    return FrameSet(torch.cat(images), torch.cat(targets), torch.cat(eps), torch.cat(idx), tuple(lengths))


def _segments(lengths: Sequence[int]) -> list[tuple[int, int]]:
    """(first row, length) of each episode of ``lengths`` stacked in order."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(lengths) else []
    return [(int(s), int(n)) for s, n in zip(starts, lengths)]


def epoch_windows(lengths: Sequence[int], window: int, rng: np.random.Generator,
                  segments: Sequence[tuple[int, int]] | None = None) -> list[np.ndarray]:
    """Row indices of one epoch's windows, shuffled: every frame once, each window at most
    ``window`` consecutive frames of one episode, cut at a random phase per epoch. ``segments``
    ((first row, length) runs of consecutive frames) replace the episodes of ``lengths`` when given."""
    phase = int(rng.integers(window))
    windows: list[np.ndarray] = []
    for start, n in (segments if segments is not None else _segments(lengths)):
        for s in range(-phase, n, window):
            lo, hi = max(s, 0), min(s + window, n)
            if hi > lo:
                windows.append(np.arange(start + lo, start + hi))
    return [windows[i] for i in rng.permutation(len(windows))]


def epoch_batches(lengths: Sequence[int], window: int, batch_size: int, rng: np.random.Generator,
                  segments: Sequence[tuple[int, int]] | None = None) -> list[np.ndarray]:
    """Minibatches of one epoch: ``batch_size // window`` windows each (at least one)."""
    windows = epoch_windows(lengths, window, rng, segments)
    per_batch = max(1, batch_size // window)
    return [np.concatenate(windows[b : b + per_batch]) for b in range(0, len(windows), per_batch)]


def validation_split(lengths: Sequence[int], window: int, fraction: float,
                     seed: int) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Hold out whole windows: each episode cut into ``window`` consecutive frames, a ``fraction``
    of those windows (at least one when fraction > 0 and there are two or more, never all) drawn
    with ``seed``. Returns the training segments ((first row, length) runs of consecutive frames)
    and the held-out rows."""
    chunks = [(s + lo, s + min(lo + window, n)) for s, n in _segments(lengths) for lo in range(0, n, window)]
    count = int(round(fraction * len(chunks)))
    if fraction > 0 and len(chunks) >= 2:
        count = min(max(count, 1), len(chunks) - 1)
    else:
        count = 0
    held = np.zeros(sum(lengths), dtype=bool)
    picked = np.random.default_rng([seed, 1]).choice(len(chunks), size=count, replace=False) if count else []
    for c in picked:
        held[chunks[int(c)][0] : chunks[int(c)][1]] = True
    segments: list[tuple[int, int]] = []
    for start, n in _segments(lengths):
        run = None
        for r in range(start, start + n):
            if held[r]:
                run = None
            elif run is None:
                run = len(segments)
                segments.append((r, 1))
            else:
                segments[run] = (segments[run][0], segments[run][1] + 1)
    return segments, np.flatnonzero(held)


def _objective(model: SpatialAutoencoder, data: FrameSet, rows: torch.Tensor,
               slowness_weight: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-frame reconstruction errors, per-triplet g_slow and L_DSAE on ``rows``."""
    points, recon = model(to_input(data.images[rows]))
    rec = reconstruction_error(recon, data.targets[rows])
    slow = g_slow(points, data.episode_index[rows], data.frame_index[rows])
    slow_mean = slow.mean() if slow.numel() else points.new_zeros(())
    return rec, slow, rec.mean() + slowness_weight * slow_mean


def train_autoencoder(
    frames_per_episode: Sequence[np.ndarray],
    settings: AutoencoderSettings,
    seed: int,
    train: AutoencoderTraining = AutoencoderTraining(),
    progress: bool = True,
) -> tuple[SpatialAutoencoder, TrainingHistory]:
    """Fit the spatial autoencoder by Adam on L_DSAE = mean_t ||I_t - h_dec(f_t)||^2 +
    w_slow * mean_t g_slow(f_t), on the frames outside the held-out windows
    (:func:`validation_split`), whose L_DSAE is the validation loss. Same frames + settings + seed
    give the same weights, whatever torch's thread count (training runs on one thread, see
    :func:`single_thread`)."""
    if train.window < 3 and train.slowness_weight > 0:
        raise ValueError("g_slow needs windows of at least 3 frames")
    data = prepare_frame_set(frames_per_episode, settings)
    segments, held_out = validation_split(data.lengths, train.window, train.validation_fraction, seed)
    held = torch.from_numpy(held_out)
    rng = np.random.default_rng(seed)
    history = TrainingHistory(validation_frames=len(held_out))
    with single_thread(), deterministic(seed):
        model = SpatialAutoencoder(settings)
        optimizer = Adam(model.parameters(), lr=train.lr)
        model.train()
        bar = tqdm(range(train.epochs), desc="features: training", unit="epoch", disable=not progress)
        for _ in bar:
            sums = np.zeros(3)
            counts = np.zeros(2)
            for rows in epoch_batches(data.lengths, train.window, train.batch_size, rng, segments):
                r = torch.from_numpy(rows)
                rec, slow, loss = _objective(model, data, r, train.slowness_weight)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                sums += [rec.sum().item(), slow.sum().item(), loss.item() * len(rows)]
                counts += [len(rows), slow.numel()]
            history.reconstruction.append(sums[0] / counts[0])
            history.slowness.append(sums[1] / max(counts[1], 1))
            history.loss.append(sums[2] / counts[0])
            if len(held):
                model.eval()
                with torch.no_grad():
                    rec, slow, loss = _objective(model, data, held, train.slowness_weight)
                model.train()
                history.validation_reconstruction.append(rec.mean().item())
                history.validation_slowness.append(slow.mean().item() if slow.numel() else 0.0)
                history.validation_loss.append(loss.item())
            bar.set_postfix(recon=f"{history.reconstruction[-1]:.4g}", slow=f"{history.slowness[-1]:.3g}")
    model.eval()
    return model, history
