"""Facial marker layouts: which MPEG-4 feature point each marker sits on, its colour class, and its rough
neutral position on a normalised face (``docs/layout-format.md``).

Normalised face coordinates: image axes (x right, y down) of a frontal, non-mirrored view, origin
between the pupils, unit = the distance between the pupils. So the face's left eye is at (0.5, 0).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fdp import FDP_IDS, RIGID_FDPS
from .segment import MODES, MarkerClass, MarkerRange

__all__ = ["LayoutMarker", "MarkerLayout", "load_layout", "load_override"]


@dataclass(frozen=True, slots=True)
class LayoutMarker:
    fdp: str
    colour: str
    neutral_xy: tuple[float, float]


@dataclass(frozen=True, slots=True)
class MarkerLayout:
    """A marker set-up.

    Attributes
    ----------
    name : str
    markers : tuple of LayoutMarker
    ranges : {colour class: MarkerRange}
        Ranges set by hand; classes without one are calibrated from the first frames.
    mode : str or None
        The segmentation mode the set-up is for (the command line's ``--marker-mode`` wins).
    camera : {"head-mounted", "static"}
        A static camera sees head motion, which is removed with the rigid markers (or the head pose).
    """

    name: str
    markers: tuple[LayoutMarker, ...]
    ranges: dict[str, MarkerRange] = field(default_factory=dict)
    mode: str | None = None
    camera: str = "head-mounted"
    min_area_px: int = 4
    max_area_px: int = 2000

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.fdp for m in self.markers)

    @property
    def neutral(self) -> np.ndarray:
        """(N, 2) normalised neutral positions."""
        return np.array([m.neutral_xy for m in self.markers], dtype=np.float64)

    @property
    def colours(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(m.colour for m in self.markers))

    def counts(self) -> dict[str, int]:
        return {c: sum(m.colour == c for m in self.markers) for c in self.colours}

    def classes(self) -> dict[str, MarkerClass] | None:
        """Marker classes when every colour has a range set by hand, else None (calibrate)."""
        if any(c not in self.ranges for c in self.colours):
            return None
        return {c: MarkerClass(c, n, self.ranges[c], self.min_area_px, self.max_area_px)
                for c, n in self.counts().items()}

    @property
    def rigid(self) -> tuple[str, ...]:
        return tuple(n for n in self.names if n in RIGID_FDPS)


def load_layout(path: str | os.PathLike) -> MarkerLayout:
    """Read a layout file.

    Raises
    ------
    InputError
        Naming the offending marker or field.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"marker layout {str(path)!r} does not exist")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"marker layout {str(path)!r} is not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != "mocap2anim.layout":
        raise InputError(f"marker layout {str(path)!r}: format is "
                         f"{doc.get('format') if isinstance(doc, dict) else None!r}, expected "
                         f"'mocap2anim.layout'")
    rows = doc.get("markers")
    if not isinstance(rows, list) or len(rows) < 2:
        raise InputError(f"marker layout {str(path)!r}: 'markers' must list at least two markers")
    markers = []
    for i, row in enumerate(rows):
        where = f"markers[{i}]"
        try:
            fdp, colour, (x, y) = str(row["fdp"]), str(row["colour"]), row["neutral_xy"]
            markers.append(LayoutMarker(fdp, colour, (float(x), float(y))))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"marker layout {str(path)!r}: {where} needs fdp, colour and "
                             "neutral_xy [x, y]") from None
        if fdp not in FDP_IDS:
            raise InputError(f"marker layout {str(path)!r}: {where}.fdp {fdp!r} is not an MPEG-4 feature "
                             f"point")
    names = [m.fdp for m in markers]
    if len(set(names)) != len(names):
        raise InputError(f"marker layout {str(path)!r}: feature points repeat: "
                         f"{sorted({n for n in names if names.count(n) > 1})}")
    ranges = {}
    for colour, r in (doc.get("ranges") or {}).items():
        try:
            ranges[colour] = MarkerRange(**r)
        except TypeError as exc:
            raise InputError(f"marker layout {str(path)!r}: ranges.{colour}: {exc}") from None
    mode = doc.get("mode")
    if mode is not None and mode not in MODES:
        raise InputError(f"marker layout {str(path)!r}: mode {mode!r}, expected one of {', '.join(MODES)}")
    camera = doc.get("camera", "head-mounted")
    if camera not in ("head-mounted", "static"):
        raise InputError(f"marker layout {str(path)!r}: camera {camera!r}, expected 'head-mounted' or "
                         f"'static'")
    return MarkerLayout(str(doc.get("name", p.stem)), tuple(markers), ranges, mode, camera,
                        int(doc.get("min_area_px", 4)), int(doc.get("max_area_px", 2000)))


def load_override(path: str | os.PathLike, layout: MarkerLayout) -> dict[str, np.ndarray]:
    """A manual first-frame labelling: ``{"8.3": [x, y], ...}`` image positions, for markers to pin."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"label override {str(path)!r} cannot be read ({exc})") from None
    out = {}
    for fdp, xy in doc.items():
        if fdp not in layout.names:
            raise InputError(f"label override {str(path)!r}: {fdp!r} is not a marker of layout "
                             f"{layout.name!r}")
        out[fdp] = np.asarray(xy, dtype=np.float64)
    return out
