"""A board of square tags on a head band: several tags, one rigid pose.

One tag facing the camera has two poses that reproject almost alike (its tilt is least determined
there), and a 40-60 px tag's tilt is known to a few tenths of a degree a frame. Tags set at angles
around a head band fix both: when the head faces the camera the side tags are seen at an angle, and
all their corners constrain one pose. The board file says where every tag's corners lie on the band.

The **board frame** is that of a single tag (OpenCV's marker frame: x right, y up, z out of the tag
towards the viewer); for :meth:`TagBoard.head_band` it is the middle tag's, so a board behaves like
its middle tag would alone, only better determined.

File format (JSON)::

    {"format": "mocap2anim.tag_board", "version": 1, "dictionary": "apriltag_36h11",
     "tags": [{"id": 2, "corners_m": [[x, y, z] x 4]}, ...]}

with each tag's black-square corners top-left, top-right, bottom-right, bottom-left of the tag image,
in metres in the board frame.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..aruco import aruco_dictionary
from ..atomic import atomic_output
from ..errors import InputError
from ..json_files import read_json_document

__all__ = ["TagBoard", "load_board", "save_board", "BOARD_FORMAT", "board_strip_image", "write_strip_image",
           "band_spacing_deg", "square_corners"]

BOARD_FORMAT = "mocap2anim.tag_board"
#: Neighbouring tags on a band leave this much (metres) between their white quiet zones.
BAND_GAP_M = 0.003
#: A tag whose corners are further than this (metres) from a flat square of its own mean side is
#: refused: the file is wrong, or the corners are out of order.
SQUARE_TOLERANCE_M = 5e-4


def square_corners(side_m: float) -> np.ndarray:
    """(4, 3) corners of a tag's black square of side ``side_m`` in its own frame: OpenCV's
    ``SOLVEPNP_IPPE_SQUARE`` order (top-left, top-right, bottom-right, bottom-left) and axes (x right,
    y up, z out of the tag), centred at 0."""
    h = side_m / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)


def _tag_frame(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(R (3, 3), t (3,), side, misfit): the rigid motion taking :func:`square_corners` of the tag's
    mean side onto its (4, 3) corners, that side, and the largest distance (metres) between the two
    after it."""
    side = float(np.mean(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)))
    square = square_corners(side)
    c = corners.mean(axis=0)
    u, _, vt = np.linalg.svd((corners - c).T @ square)
    d = np.sign(np.linalg.det(u @ vt))
    R = u @ np.diag([1, 1, d]) @ vt
    misfit = float(np.abs(square @ R.T + c - corners).max())
    return R, c, side, misfit


@dataclass(frozen=True)
class TagBoard:
    """Tags of one dictionary fixed on one rigid band.

    Attributes
    ----------
    dictionary : str
        The tags' dictionary (see :data:`mocap2anim.aruco.DICTIONARIES`).
    ids : tuple of int
        The tags' ids, unique.
    corners_m : (N, 4, 3) float array
        Each tag's black-square corners (top-left, top-right, bottom-right, bottom-left of the tag
        image) in the board frame, metres.
    """

    dictionary: str
    ids: tuple[int, ...]
    corners_m: np.ndarray

    def __post_init__(self):
        corners = np.asarray(self.corners_m, np.float64)
        if corners.ndim != 3 or corners.shape[1:] != (4, 3) or len(corners) != len(self.ids):
            raise InputError(f"tag board: corners must be (tags, 4, 3), one per id; got {corners.shape} "
                             f"for {len(self.ids)} id(s)")
        if len(self.ids) == 0:
            raise InputError("tag board: no tags")
        if len(set(self.ids)) != len(self.ids):
            raise InputError(f"tag board: ids {list(self.ids)} repeat")
        if not np.isfinite(corners).all():
            raise InputError("tag board: a corner is not a finite number")
        aruco_dictionary(self.dictionary)
        for i, c in zip(self.ids, corners):
            R, _, _, misfit = _tag_frame(c)
            if misfit > SQUARE_TOLERANCE_M or np.linalg.det(R) < 0.5:
                raise InputError(f"tag board: tag {i}'s corners are not a square in the order top-left, "
                                 f"top-right, bottom-right, bottom-left ({misfit * 1000:.1f} mm off)")
        object.__setattr__(self, "corners_m", corners)
        object.__setattr__(self, "ids", tuple(int(i) for i in self.ids))

    def __len__(self) -> int:
        return len(self.ids)

    def index(self, marker_id: int) -> int:
        """Position of ``marker_id`` in :attr:`ids` (ValueError if not on the board)."""
        return self.ids.index(int(marker_id))

    def tag_pose(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(R (3, 3), t (3,), side_m): tag ``k``'s frame in the board frame (a point p of the tag's
        canonical square lies at ``R @ p + t`` on the board)."""
        R, t, side, _ = _tag_frame(self.corners_m[k])
        return R, t, side

    @property
    def planar(self) -> bool:
        """All corners on one plane (within 0.1 mm): then the board keeps a flat square's two poses."""
        pts = self.corners_m.reshape(-1, 3)
        s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        return bool(s[-1] / np.sqrt(len(pts)) < 1e-4)

    @classmethod
    def head_band(cls, ids, size_m: float, radius_m: float, spacing_deg: float,
                  dictionary: str = "apriltag_36h11") -> "TagBoard":
        """Tags of side ``size_m`` standing upright on a band of radius ``radius_m`` around the head,
        ``spacing_deg`` apart about its vertical axis, left to right in the order of ``ids``, the
        middle of them facing straight out; each tag flat (on stiff card) and tangent to the band at
        its centre. The board frame is the middle tag's (the middle one of an even count lies
        between the two middle tags, facing out, on the band)."""
        ids = [int(i) for i in ids]
        if not (size_m > 0 and radius_m > 0 and spacing_deg >= 0):
            raise InputError(f"head band: size {size_m}, radius {radius_m} and spacing {spacing_deg} must be "
                             f"positive")
        angles = np.deg2rad(spacing_deg) * (np.arange(len(ids)) - (len(ids) - 1) / 2)
        h = size_m / 2
        corners = []
        for a in angles:
            centre = np.array([radius_m * np.sin(a), 0.0, radius_m * (np.cos(a) - 1)])
            right = np.array([np.cos(a), 0.0, -np.sin(a)])
            up = np.array([0.0, 1.0, 0.0])
            corners.append([centre - h * right + h * up, centre + h * right + h * up,
                            centre + h * right - h * up, centre - h * right - h * up])
        return cls(dictionary, tuple(ids), np.array(corners))

    def to_json(self) -> dict:
        return {"format": BOARD_FORMAT, "version": 1, "dictionary": self.dictionary,
                "tags": [{"id": i, "corners_m": np.round(c, 7).tolist()}
                         for i, c in zip(self.ids, self.corners_m)]}


def load_board(path: str | os.PathLike) -> TagBoard:
    """Read a tag board file.

    Raises
    ------
    InputError
        Missing, not JSON, wrong format, or tags that are not squares (named in the message).
    """
    doc = read_json_document(path, "tag board file", BOARD_FORMAT)
    try:
        tags = doc["tags"]
        ids = tuple(int(t["id"]) for t in tags)
        corners = np.array([t["corners_m"] for t in tags], dtype=np.float64)
        return TagBoard(str(doc.get("dictionary", "apriltag_36h11")), ids, corners)
    except KeyError as exc:
        raise InputError(f"tag board file {str(path)!r}: field {exc.args[0]!r} is missing") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"tag board file {str(path)!r}: {exc}") from None
    except InputError as exc:
        raise InputError(f"tag board file {str(path)!r}: {exc}") from None


def save_board(board: TagBoard, path: str | os.PathLike, force: bool = False) -> Path:
    """Write a tag board file atomically."""
    with atomic_output(path, force) as tmp:
        tmp.write_text(json.dumps(board.to_json(), indent=1) + "\n", encoding="utf-8")
    return Path(path)


def board_strip_image(board: TagBoard, dpi: float = 300.0) -> np.ndarray:
    """A printable strip of the board's tags at their true size, left to right, each with a white
    quiet zone of one cell, a thin grey cut line around it and its id and size written below, and a
    5 mm white margin round the strip; ``(H, W)`` uint8.

    Cut the tags out, glue each on stiff card and fix them on the band so that their centres and
    angles match the board file (for :meth:`TagBoard.head_band`: centres ``radius * spacing`` apart
    along the band)."""
    import cv2

    dictionary = aruco_dictionary(board.dictionary)
    cells = dictionary.markerSize + 2
    px_per_m = dpi / 0.0254
    tiles = []
    for k, marker_id in enumerate(board.ids):
        size_m = board.tag_pose(k)[2]
        side_px = max(cells, int(round(size_m * px_per_m)))
        # Cells of the true size, a pixel more or less each (nearest-neighbour from an exact pattern).
        tag = cv2.resize(cv2.aruco.generateImageMarker(dictionary, marker_id, cells * 16), (side_px, side_px),
                         interpolation=cv2.INTER_NEAREST)
        quiet = int(np.ceil(side_px / cells))
        tile = np.pad(tag, quiet, constant_values=255)
        tile[[0, -1], :] = 160
        tile[:, [0, -1]] = 160
        caption = np.full((max(24, quiet), tile.shape[1]), 255, np.uint8)
        scale = caption.shape[0] / 40
        cv2.putText(caption, f"id {marker_id}  {size_m * 1000:g} mm",
                    (quiet // 2, int(caption.shape[0] * 0.75)), cv2.FONT_HERSHEY_SIMPLEX, scale, 0,
                    max(1, int(round(2 * scale))), cv2.LINE_AA)
        tiles.append(np.vstack([tile, caption]))
    height = max(t.shape[0] for t in tiles)
    gap = int(round(0.005 * px_per_m))
    row = []
    for t in tiles:
        top = (height - t.shape[0]) // 2
        row.append(np.pad(t, ((top, height - t.shape[0] - top), (gap, gap)), constant_values=255))
    # A white margin all round: printers do not print to the paper's edge, and detectors look for
    # tags away from the picture's.
    return np.pad(np.concatenate(row, axis=1), gap, constant_values=255)


def band_spacing_deg(size_m: float, radius_m: float, dictionary: str = "apriltag_36h11",
                     spacing_deg: float | None = None) -> float:
    """The angle between neighbouring tags of a head band: ``spacing_deg``, or by default the least at
    which flat tags of ``size_m`` with their one-cell quiet zones and :data:`BAND_GAP_M` between them
    fit on a band of ``radius_m``.

    Raises
    ------
    InputError
        The given spacing makes neighbouring tags overlap, or the band is too small for the tags.
    """
    cells = aruco_dictionary(dictionary).markerSize + 2
    width = size_m * (cells + 2) / cells + BAND_GAP_M          # tag, quiet zones and the gap between
    # Two flat tags tangent to the band a apart: their planes meet r tan(a/2) from each tag's centre.
    if width / 2 >= radius_m:
        raise InputError(f"a band of radius {radius_m * 1000:g} mm is too small for {size_m * 1000:g} mm "
                         f"tags")
    least = float(np.rad2deg(2 * np.arctan(width / 2 / radius_m)))
    if spacing_deg is None:
        return least
    if spacing_deg < least - 1e-9:
        raise InputError(f"--spacing-deg {spacing_deg:g}: {size_m * 1000:g} mm tags with their margins "
                         f"need at least {least:.1f} deg on a {radius_m * 1000:g} mm band")
    return float(spacing_deg)


def write_strip_image(board: TagBoard, path: str | os.PathLike, dpi: float = 300.0,
                      force: bool = False) -> Path:
    """Write :func:`board_strip_image` as a PNG (atomically), its resolution recorded in the file."""
    import cv2

    from ..errors import OutputError

    image = board_strip_image(board, dpi)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OutputError(f"could not encode {str(path)!r} as PNG")
    with atomic_output(path, force) as tmp:
        tmp.write_bytes(_with_dpi(data.tobytes(), dpi))
    return Path(path)


def _with_dpi(png: bytes, dpi: float) -> bytes:
    """The PNG with a pHYs chunk saying ``dpi`` (so it prints at true size)."""
    import struct
    import zlib

    ppm = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    end_of_ihdr = 8 + 8 + 13 + 4
    return png[:end_of_ihdr] + chunk + png[end_of_ihdr:]
