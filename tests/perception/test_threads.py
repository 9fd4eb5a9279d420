"""The trained autoencoder does not depend on torch's intra-op thread count (docs/design.md §5, determinism):
with 2 threads, conv/batch-norm backward reductions are split differently and round differently, and
on reach_visual that alone moved the best kept point's |corr| with the target disk from 0.998 to 0.82
(benchmarks/studies/reach_visual_features.py --threads 1 / 2)."""

from __future__ import annotations

import numpy as np
import torch

from gcl.perception import AutoencoderSettings, AutoencoderTraining, train_autoencoder
from gcl.perception.encoder import encoder_from_model
from gcl.perception.training import single_thread

from perception_blobs import blob_episodes


def _train_with_threads(threads: int):
    """2 epochs on 2 tiny blob episodes with the default channel widths (large enough for torch to
    split its reductions across threads), under ``threads`` intra-op threads."""
    frames, _ = blob_episodes(n=2, length=16, size=40)
    settings = AutoencoderSettings(image_size=(40, 40), points=4)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model, history = train_autoencoder(frames, settings, 5, AutoencoderTraining(epochs=2, batch_size=8),
                                           progress=False)
        assert torch.get_num_threads() == threads  # the caller's thread count is restored
        features = encoder_from_model(model, np.ones(4, dtype=bool), {}).encode(np.concatenate(frames))
    finally:
        torch.set_num_threads(previous)
    return model.state_dict(), history, features


def test_weights_and_features_are_bit_identical_with_1_and_2_threads() -> None:
    s1, h1, f1 = _train_with_threads(1)
    s2, h2, f2 = _train_with_threads(2)
    assert s1.keys() == s2.keys()
    differing = [k for k in s1 if not torch.equal(s1[k], s2[k])]
    assert differing == []
    assert h1.loss == h2.loss and h1.reconstruction == h2.reconstruction
    assert np.array_equal(f1, f2)


def test_single_thread_restores_the_thread_count_also_on_error() -> None:
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with single_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        try:
            with single_thread():
                raise KeyError("boom")
        except KeyError:
            pass
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
