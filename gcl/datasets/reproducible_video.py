"""Bit-reproducible H.264 encoding for lerobot's video writer ("same inputs + seed → same outputs").

lerobot 0.4.4 encodes ``vcodec="h264"`` with libx264 (``g=2``, ``crf=30``, x264's defaults:
one B-frame, macroblock-tree rate control). With B-frames, x264's mb-tree propagation reads heap
memory it never initialised, so the bytes of the first GOPs of an encoder instance depend on what
the process freed earlier: identical frames give different mp4 bytes and decoded pixels from run
to run (reproduced with bare PyAV by changing only ``MALLOC_PERTURB_``). ``bframes=0`` removes the
dependence at the same size and PSNR (``mbtree=0`` does too, at ~1.5x the size). Decoding is
bit-exact by the H.264 spec and needs no change.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

X264_PARAMS = "bframes=0"


@contextmanager
def reproducible_h264() -> Iterator[None]:
    """While active, lerobot's h264 encoders (PNG and streaming paths) run with ``X264_PARAMS``."""
    from lerobot.datasets import video_utils

    original = video_utils._get_codec_options

    def codec_options(vcodec: str, g: int | None = 2, crf: int | None = 30, preset: int | None = None) -> dict:
        options = original(vcodec, g, crf, preset)
        if vcodec == "h264":
            options["x264-params"] = ":".join(p for p in (options.get("x264-params"), X264_PARAMS) if p)
        return options

    video_utils._get_codec_options = codec_options
    try:
        yield
    finally:
        video_utils._get_codec_options = original
