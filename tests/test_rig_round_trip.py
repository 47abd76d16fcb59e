"""The sample rig driven by a face's own motion puts its feature points where the face's were.

A face's feature points are moved by hand-made expressions (a jaw opening with the lower lip on it, a
smile, a lip raised, brows up), turned into FAPs by the encoder (:func:`mocap2anim.mpeg4.faps_from_points`),
mapped by the ``fap`` and ``arkit`` presets and applied to the shipped rig's own blend shapes
(``rigs/head_rig.usda``, read with usd-core): the rig's vertex at each feature point must move as the
face's point did. A rig whose jaw also carries the lower lip that the lip's own FAP moves (the lip
drops twice), or whose lip keys drag the other lip, fails.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "rigs" / "head_rig.usda"
sys.path.insert(0, str(ROOT / "rigs"))

from build_rigs import FDP_XY, HEAD_CENTRE, RIG_FAPU  # noqa: E402

from mocap2anim.mpeg4 import Fapus, faps_from_points, fill_absent_faps  # noqa: E402
from mocap2anim.retarget import apply_mapping, resolve_mapping  # noqa: E402

MM = 0.001
#: The demo's eleven markers, and the feature points the landmark tracker gives that the rig has.
DEMO_FDPS = ("4.1", "4.2", "4.5", "4.6", "8.1", "8.2", "8.3", "8.4", "2.1", "9.1", "9.2")
LANDMARK_FDPS = ("2.1", "2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9", "4.1", "4.2", "4.3", "4.4",
                 "4.5", "4.6", "8.1", "8.2", "8.3", "8.4", "8.5", "8.6", "8.7", "8.8", "9.1", "9.2", "9.3")


def _expressions() -> dict[str, dict[str, tuple[float, float]]]:
    """{name: {FDP: (dx, dy)}} in metres, face axes (x the face's left, y up); points not named hold."""
    d = 8 * MM
    jaw = {"2.1": (0, -d), "2.3": (0, -d), "8.2": (0, -d), "8.7": (0, -0.9 * d), "8.8": (0, -0.9 * d),
           "2.8": (0, -0.9 * d), "2.9": (0, -0.9 * d),
           "2.4": (0, -0.35 * d), "2.5": (0, -0.35 * d), "8.3": (0, -0.35 * d), "8.4": (0, -0.35 * d)}
    # (A smile stretches the lips: a side, half-way out, moves out half as far as the corner.)
    smile = {"8.3": (3 * MM, 4 * MM), "2.4": (3 * MM, 4 * MM), "8.4": (-3 * MM, 4 * MM),
             "2.5": (-3 * MM, 4 * MM), "8.5": (1.5 * MM, 1.5 * MM), "8.6": (-1.5 * MM, 1.5 * MM),
             "8.7": (1.5 * MM, 1 * MM), "8.8": (-1.5 * MM, 1 * MM), "2.6": (1.5 * MM, 1.5 * MM),
             "2.7": (-1.5 * MM, 1.5 * MM), "2.8": (1.5 * MM, 1 * MM), "2.9": (-1.5 * MM, 1 * MM)}
    upper_lip_up = {k: (0, 3 * MM) for k in ("8.1", "8.5", "8.6", "2.2", "2.6", "2.7")}
    lower_lip_down = {k: (0, -4 * MM) for k in ("8.2", "8.7", "8.8", "2.3", "2.8", "2.9")}
    brows_up = {k: (0, 4 * MM) for k in ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6")}
    return {"jaw opening, the lower lip on it": jaw, "smile": smile, "upper lip raised": upper_lip_up,
            "lower lip lowered, jaw still": lower_lip_down, "brows raised": brows_up}


def _rig():
    """The shipped rig's head: points (V, 2) in the head joint's face plane (x the face's left, y up) of
    the front's vertices, and {blend shape: (V, 3) offsets}."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(RIG))
    head = stage.GetPrimAtPath("/Face/Head")
    points = np.array(UsdGeom.Mesh(head).GetPointsAttr().Get(), float) - HEAD_CENTRE
    binding = UsdSkel.BindingAPI(head)
    names = list(binding.GetBlendShapesAttr().Get())
    offsets = {}
    for name, target in zip(names, binding.GetBlendShapeTargetsRel().GetTargets()):
        shape = UsdSkel.BlendShape(stage.GetPrimAtPath(target))
        full = np.zeros_like(points)
        full[np.array(shape.GetPointIndicesAttr().Get(), int)] = np.array(shape.GetOffsetsAttr().Get(), float)
        offsets[name] = full
    return points, offsets


@pytest.fixture(scope="module")
def rig():
    return _rig()


def _vertex_at(points: np.ndarray, fdp: str) -> int:
    """The front vertex nearest the rig's feature point."""
    fx, fy = FDP_XY[fdp]
    d = np.hypot(points[:, 0] - fx, points[:, 1] - fy) + 1e3 * (points[:, 2] <= 0)
    return int(np.argmin(d))


def _rig_motion(rig, moves: dict[str, tuple[float, float]], tracked: tuple[str, ...], preset: str):
    """{FDP: (2,) the rig's displacement there} for each tracked feature point, after the face's points
    moved by ``moves`` were tracked, encoded and mapped."""
    points, offsets = rig
    px_per_m = 4000.0                                       # an image of the face, y down
    names = tuple(tracked)
    neutral = np.array([[FDP_XY[k][0], -FDP_XY[k][1]] for k in names]) * px_per_m
    shift = np.array([moves.get(k, (0.0, 0.0)) for k in names]) * [1, -1]
    moved = neutral + shift * px_per_m
    units = {u: v * px_per_m for u, v in RIG_FAPU.items()}
    fapus = Fapus(**units, measured=tuple(units))
    faps = faps_from_points(moved[None], names, neutral, fapus)
    keys, weights, _ = apply_mapping(fill_absent_faps(faps), resolve_mapping(preset))     # as an export does
    shown = sum(np.nan_to_num(w) * offsets[k] for k, w in zip(keys, weights[0]) if k in offsets)
    return {k: np.asarray(shown)[_vertex_at(points, k), :2] for k in names}


@pytest.mark.parametrize("preset", ["fap", "arkit"])
@pytest.mark.parametrize("layout", ["demo", "landmarks"])
def test_the_rig_moves_each_tracked_feature_point_as_the_face_moved_it(rig, preset, layout):
    tracked = DEMO_FDPS if layout == "demo" else LANDMARK_FDPS
    report = {}
    for name, moves in _expressions().items():
        shown = _rig_motion(rig, moves, tracked, preset)
        largest = max(np.hypot(*m) for m in moves.values())
        err = {k: float(np.hypot(*(shown[k] - np.array(moves.get(k, (0, 0)))))) for k in tracked}
        worst = max(err, key=err.get)
        report[name] = (worst, round(err[worst] / MM, 2), round(largest / MM, 2))
    print(f"{preset} / {layout}: worst point per expression (FDP, mm off, mm moved):", report)
    bad = {n: r for n, r in report.items() if r[1] > 0.2 * r[2] + 0.3}
    assert not bad, bad


BROW_KEYS = [f"raise_{side}_{part}_eyebrow" for side in "lr" for part in "imo"]


@pytest.mark.parametrize("key", BROW_KEYS)
def test_a_raised_brow_slides_over_the_head_and_keeps_its_outline(rig, key):
    """A brow key at full scale (11.7 mm) moves the skin over the skull: no point stands out of the face's
    surface, none goes beyond the head's outline seen from the front (the rig before this lifted the
    forehead straight up, 10-33 mm out of the surface)."""
    from build_rigs import HEAD_RADII, _surface_z

    points, offsets = rig
    moved = np.flatnonzero(np.linalg.norm(offsets[key], axis=1) > 1e-5)
    after = points[moved] + offsets[key][moved]
    out = after[:, 2] - _surface_z(after[:, 0], after[:, 1])
    assert moved.size > 50 and out.max() < 1 * MM, out.max() / MM
    radial = lambda p: (p[:, 0] / HEAD_RADII[0]) ** 2 + (p[:, 1] / HEAD_RADII[1]) ** 2   # noqa: E731
    assert radial(after).max() <= max(radial(points[moved]).max(), 0.97) + 1e-6


def test_the_lips_and_brows_edges_follow_their_outlines():
    """Where the lips or a brow meet the skin the mesh's vertices lie on the part's outline (the lips'
    ellipse, the brow's arch), not on the mesh's rows and columns, which showed the edges in steps."""
    from build_rigs import BROW_X, BROW_Y, HEAD_PARTS, LIPS_RADII, MOUTH_Y, _brow_top, head_geometry

    g = head_geometry()
    head, counts, idx, parts = g["head_points"], g["counts"], g["indices"], g["head_parts"]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    faces = [idx[s:s + n] for s, n in zip(starts, counts)]

    def edge(part: str) -> np.ndarray:
        inside = {int(v) for f, p in zip(faces, parts) if p == HEAD_PARTS.index(part) for v in f}
        skin = {int(v) for f, p in zip(faces, parts) if p == HEAD_PARTS.index("skin") for v in f}
        v = np.array(sorted(inside & skin))
        return head[v[head[v, 2] > 0]]

    lips = edge("lips")
    ellipse = np.hypot(lips[:, 0] / LIPS_RADII[0], (lips[:, 1] - MOUTH_Y) / LIPS_RADII[1])
    assert len(lips) > 30 and np.abs(ellipse - 1).max() < 0.01, np.abs(ellipse - 1).max()
    brows = edge("brows")
    ax, y = np.abs(brows[:, 0]), brows[:, 1]
    off = np.minimum.reduce([np.abs(y - BROW_Y), np.abs(y - np.minimum(_brow_top(ax), 0.058)),
                             np.abs(ax - BROW_X[0]), np.abs(ax - BROW_X[1])])
    assert len(brows) > 30 and off.max() < 0.1 * MM, off.max() / MM
