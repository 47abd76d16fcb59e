"""Frame rates as rationals, in one place: read (``parse_fps``), written (``format_fps``), and as Blender
stores them (``render.fps`` / ``render.fps_base``, both ways). Standard library only."""

from __future__ import annotations

import math
from fractions import Fraction

__all__ = ["parse_fps", "format_fps", "fps_to_blender", "fps_from_blender"]


def parse_fps(value: str | int | float | Fraction) -> Fraction:
    """Parse a frame rate given as ``"24"``, ``"30000/1001"``, an int, a Fraction or a decimal.

    A decimal within 0.002 of an NTSC rate (``23.976``, ``29.97``, ``59.94``) means that rate exactly
    (``24000/1001``, ...), since that is what such a label stands for.

    Raises
    ------
    ValueError
        The value is not a positive, finite rate.
    """
    try:
        if isinstance(value, Fraction):
            rate = value
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise ValueError
            rate = Fraction(value)
        else:
            rate = Fraction(str(value).strip())
    except (ValueError, ZeroDivisionError):
        raise ValueError(f"frame rate {value!r} is not a number or a ratio such as 30000/1001") from None
    if rate <= 0:
        raise ValueError(f"frame rate {value!r} is not positive")
    if rate.denominator != 1 and not (isinstance(value, str) and "/" in value) and not isinstance(value,
                                                                                                  Fraction):
        ntsc = Fraction(round(float(rate) * 1.001) * 1000, 1001)
        if abs(float(rate - ntsc)) < 0.002:
            return ntsc
        rate = rate.limit_denominator(1001)
    return rate


def format_fps(rate: Fraction | None) -> str | None:
    """``Fraction(30000, 1001)`` -> ``"30000/1001"``, ``Fraction(24)`` -> ``"24"``."""
    if rate is None:
        return None
    return str(rate.numerator) if rate.denominator == 1 else f"{rate.numerator}/{rate.denominator}"


def fps_to_blender(fps) -> tuple[int, float]:
    """A rational rate -> Blender's ``(render.fps, render.fps_base)``: 30000/1001 -> (30, 1.001)."""
    rate = Fraction(fps)
    whole = max(1, round(rate))
    return int(whole), float(Fraction(whole) / rate)


def fps_from_blender(fps: int, fps_base: float) -> Fraction:
    """Blender's ``(render.fps, render.fps_base)`` -> the rational rate: (30, 1.001) -> 30000/1001."""
    return Fraction(int(fps)) / Fraction(float(fps_base)).limit_denominator(1001)
