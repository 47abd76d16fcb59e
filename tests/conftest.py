"""Shared test material, generated in code with fixed seeds."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

# Blender tests install the extension: keep Blender's user folders out of the real home directory.
# (Set before anything imports bpy; removed when the run ends, by the process that made it.)
if "BLENDER_USER_RESOURCES" not in os.environ:
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="mocap2anim-blender-user-")
    atexit.register(shutil.rmtree, os.environ["BLENDER_USER_RESOURCES"], ignore_errors=True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402


def index_image(index: int, width: int = 64, height: int = 48) -> np.ndarray:
    """A flat BGR frame whose grey level encodes ``index`` modulo 10 (steps of 20 survive lossy codecs)."""
    level = index_level(index)
    return np.full((height, width, 3), level, dtype=np.uint8)


def index_level(index: int) -> int:
    return 32 + (index % 10) * 20


def decoded_index_level(image: np.ndarray) -> float:
    return float(image.mean())


@pytest.fixture
def rng():
    return np.random.default_rng(20061214)


def irregular_times_ms(rng, n: int, start_ms: int = 0, low_ms: int = 20, high_ms: int = 60) -> np.ndarray:
    """Variable-rate timestamps on a 1 ms grid (exactly representable in mp4, mov and mkv)."""
    steps = rng.integers(low_ms, high_ms + 1, size=n - 1)
    return (start_ms + np.concatenate([[0], np.cumsum(steps)])) / 1000.0


#: Bars of :func:`code_image`: a frame number up to 2**CODE_BITS - 1, robust to any lossy codec.
CODE_BITS = 10


def code_image(number: int, width: int = 160, height: int = 120) -> np.ndarray:
    """A BGR frame showing ``number`` in binary as black and white vertical bars (bit 0 on the left)."""
    image = np.zeros((height, width, 3), dtype=np.uint8)
    bar = width // CODE_BITS
    for bit in range(CODE_BITS):
        if (number >> bit) & 1:
            image[:, bit * bar:(bit + 1) * bar] = 255
    return image


def read_code(image: np.ndarray) -> int:
    """The number :func:`code_image` drew (the centre of each bar decides its bit)."""
    bar = image.shape[1] // CODE_BITS
    return sum(1 << bit for bit in range(CODE_BITS)
               if image[:, bit * bar + bar // 4:(bit + 1) * bar - bar // 4].mean() > 128)
