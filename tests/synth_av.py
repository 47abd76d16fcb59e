"""Clips with sound whose timing is known: a bright square flashes on one frame of a variable-rate video
and the audio clicks at that frame's exact time; the audio may start before or after the video.

The container clock is what both streams share: frame ``k`` is shown at ``times_s[k]``, the audio's
first sample plays at ``audio_start_s``. Written with PyAV (H.264 + AAC in .mp4, or + PCM in .mov).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

RATE = 48000
CLICK_S = 0.002            # a 2 ms burst


def vfr_times(n: int, seed: int, start_s: float = 0.3) -> np.ndarray:
    """(n,) presentation times: a phone's variable rate, 25-45 ms between frames."""
    rng = np.random.default_rng(seed)
    return start_s + np.concatenate([[0.0], np.cumsum(rng.uniform(0.025, 0.045, n - 1))])


def click_track(duration_s: float, click_at_s: float, rate: int = RATE) -> np.ndarray:
    """(N,) float32 samples: quiet noise with a loud 2 ms burst starting at ``click_at_s``."""
    rng = np.random.default_rng(1)
    x = rng.normal(0, 0.002, int(round(duration_s * rate))).astype(np.float32)
    i = int(round(click_at_s * rate))
    x[i: i + int(CLICK_S * rate)] = 0.8
    return x


def write_av_clip(path: str | Path, times_s: np.ndarray, flash_index: int, audio_start_s: float,
                  audio_codec: str = "aac", size: tuple[int, int] = (160, 120)) -> Path:
    """Write the clip; returns its path. The audio lasts until half a second after the last frame."""
    import av

    path = Path(path)
    w, h = size
    end = float(times_s[-1]) + 0.5
    samples = click_track(end - audio_start_s, float(times_s[flash_index]) - audio_start_s)
    with av.open(str(path), "w") as out:
        v = out.add_stream("libx264", rate=30)
        v.width, v.height, v.pix_fmt = w, h, "yuv420p"
        v.codec_context.time_base = Fraction(1, 90000)
        v.options = {"bf": "0"}
        a = out.add_stream(audio_codec, rate=RATE)
        a.layout = "mono"
        a.codec_context.time_base = Fraction(1, RATE)
        packets = []
        for k, t in enumerate(times_s):
            img = np.full((h, w, 3), 40, np.uint8)
            if k == flash_index:
                img[h // 4: 3 * h // 4, w // 4: 3 * w // 4] = 255
            frame = av.VideoFrame.from_ndarray(img, format="bgr24")
            frame.pts = int(round(t * 90000))
            frame.time_base = Fraction(1, 90000)
            packets += v.encode(frame)
        packets += v.encode(None)
        fmt = "fltp" if audio_codec == "aac" else "s16"
        step = 1024
        first = int(round(audio_start_s * RATE))
        for i in range(0, len(samples), step):
            chunk = samples[i: i + step]
            data = chunk[None] if fmt == "fltp" else (chunk * 32767).astype(np.int16)[None]
            frame = av.AudioFrame.from_ndarray(data, format=fmt, layout="mono")
            frame.sample_rate = RATE
            frame.pts = first + i
            frame.time_base = Fraction(1, RATE)
            packets += a.encode(frame)
        packets += a.encode(None)
        for p in packets:
            out.mux(p)
    return path


def tone_bursts(duration_s: float, onsets_s, rate: int = RATE, freq: float = 880.0,
                length_s: float = 0.08) -> np.ndarray:
    """(N,) float32: silence with a short tone burst (raised-cosine edged) at each onset."""
    x = np.zeros(int(round(duration_s * rate)), np.float32)
    n = int(length_s * rate)
    t = np.arange(n) / rate
    burst = (0.5 * np.sin(2 * np.pi * freq * t) * np.sin(np.pi * t / length_s) ** 0.5).astype(np.float32)
    for s in onsets_s:
        i = int(round(s * rate))
        x[i: i + n] = burst[: max(0, min(n, len(x) - i))]
    return x


def add_audio(video: str | Path, out: str | Path, samples: np.ndarray, start_s: float,
              rate: int = RATE) -> Path:
    """``video``'s streams copied as they are (no re-encoding) into ``out`` with ``samples`` as an AAC track
    whose first sample plays at container time ``start_s``."""
    import av

    out = Path(out)
    with av.open(str(video)) as src, av.open(str(out), "w") as dst:
        vin = src.streams.video[0]
        vout = dst.add_stream_from_template(vin)
        a = dst.add_stream("aac", rate=rate)
        a.layout = "mono"
        a.codec_context.time_base = Fraction(1, rate)
        for packet in src.demux(vin):
            if packet.dts is None:
                continue
            packet.stream = vout
            dst.mux(packet)
        first = int(round(start_s * rate))
        for i in range(0, len(samples), 1024):
            frame = av.AudioFrame.from_ndarray(samples[None, i: i + 1024].astype(np.float32), format="fltp",
                                               layout="mono")
            frame.sample_rate, frame.pts, frame.time_base = rate, first + i, Fraction(1, rate)
            for p in a.encode(frame):
                dst.mux(p)
        for p in a.encode(None):
            dst.mux(p)
    return out
