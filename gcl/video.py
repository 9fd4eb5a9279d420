"""Bit-reproducible H.264: lerobot's dataset video writer and our own mp4 writer ("same inputs + seed →
same outputs").

lerobot 0.4.4 encodes ``vcodec="h264"`` with libx264 (``g=2``, ``crf=30``, x264's defaults:
one B-frame, macroblock-tree rate control). With B-frames, x264's mb-tree propagation reads heap
memory it never initialised, so the bytes of the first GOPs of an encoder instance depend on what
the process freed earlier: identical frames give different mp4 bytes and decoded pixels from run
to run (reproduced with bare PyAV by changing only ``MALLOC_PERTURB_``). ``bframes=0`` removes the
dependence at the same size and PSNR (``mbtree=0`` does too, at ~1.5x the size). Decoding is
bit-exact by the H.264 spec and needs no change.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from gcl.files import replacing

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


def write_video(path: Path | str, frames: Iterable[np.ndarray], fps: float, crf: int = 23) -> Path:
    """Encode uint8 (H, W, 3) frames as a reproducible h264 mp4 (yuv420p, ``X264_PARAMS``), atomically.

    Odd sides are padded by one edge pixel (yuv420p needs even sizes). Returns ``path``.
    """
    import av

    path = Path(path)
    with replacing(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = None
        for frame in frames:
            frame = np.asarray(frame, dtype=np.uint8)
            h, w = frame.shape[:2]
            if h % 2 or w % 2:
                frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            if stream is None:
                stream = container.add_stream("libx264", rate=max(1, int(round(fps))))
                stream.width, stream.height = frame.shape[1], frame.shape[0]
                stream.pix_fmt = "yuv420p"
                stream.options = {"crf": str(crf), "preset": "veryfast", "x264-params": X264_PARAMS}
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        if stream is not None:
            for packet in stream.encode():
                container.mux(packet)
    return path
