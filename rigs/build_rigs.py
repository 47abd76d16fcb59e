"""Build the sample rig: a stylised head that reads as a face (nose, brows, lips and a mouth that opens,
a chin, eye openings with eyeballs and lids that close), with one shape key per FAP the trackers drive,
the ARKit alias set, and eye bones.

    python rigs/build_rigs.py [-o rigs/] [--usd-only]

Writes ``head_rig.usda`` (UsdSkel: a SkelRoot with the Skeleton ``Skel`` — joints head, head/eye_L,
head/eye_R — a head mesh with BlendShape targets named by FAP, and two eye meshes bound to the eye
joints) and ``head_rig.blend`` (the same mesh with the same shape keys, an armature with the same
bones, eyes parented to their bones), both from one geometry, so they match. The ARKit-named shapes are
combinations of the FAP shapes
(see ``mocap2anim.retarget``'s ARKit preset), so the rig works with ``--map fap`` and ``--map arkit``.

Geometry: metres, Y up (USD) / Z up (Blender), the face looking along +z (USD) / -y (Blender, the
front view). Meshes hold world-space points; in Blender they are parented to their bones with the
parent inverse that keeps them in place, so a bone's rotation turns them about the bone's head. A shape key
moves its feature point along the FAP's direction by the FAP's full-scale value times the rig's own
FAPU (so weight 1 = full scale, see ``mocap2anim.retarget.FAP_FULL_SCALE``), and the skin around it
so that the keys of neighbouring points add up to what each point does (each key is 0 at the other
points moving along the same axis; a lip's keys stay on their side of the mouth; a brow's key slides
the skin over the skull, fading above the brow); ``open_jaw`` moves the chin and leaves the lips to
their own FAPs, as MPEG-4 defines it. The edges of the lips and brows lie on their outlines.
Bidirectional FAPs get ``slider_min = -1`` in Blender. ``tests/test_rig_round_trip.py`` drives the
shipped rig with a face's own motion and checks that its feature points follow.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mocap2anim.mpeg4 import FAP_BY_NAME, FAPS, FapValues, fill_absent_faps  # noqa: E402
from mocap2anim.retarget import _ARKIT, ARKIT_ON_THE_JAW, ARKIT_PLUS, FAP_FULL_SCALE, arkit_plus  # noqa: E402

HEAD_CENTRE = np.array([0.0, 1.6, 0.0])         # USD, the head joint
HEAD_RADII = np.array([0.075, 0.105, 0.09])      # half width, half height, half depth
EYE_OFFSET = np.array([0.032, 0.03, 0.0625])    # left eye (+x is the face's left) from the head joint
EYE_RADIUS = 0.012
#: The rig's FAPUs (metres / 1024): eye separation 64 mm, mouth width 50 mm, mouth-nose 20 mm, ...
RIG_FAPU = {"ES": 0.064 / 1024, "MW": 0.05 / 1024, "MNS": 0.02 / 1024, "ENS": 0.04 / 1024,
            "IRISD": 0.0124 / 1024}       # IRISD: the eye opening's height (a full close_t_*_eyelid shuts it)
#: Feature points on the face surface, as (x, y) in head-joint space (metres; +x the face's left).
FDP_XY = {
    "2.1": (0.0, -0.085), "2.2": (0.0, -0.048), "2.3": (0.0, -0.052), "2.4": (0.022, -0.049),
    "2.5": (-0.022, -0.049), "2.6": (0.011, -0.049), "2.7": (-0.011, -0.049), "2.8": (0.011, -0.052),
    "2.9": (-0.011, -0.052), "2.10": (0.0, -0.095),
    "3.1": (0.032, 0.036), "3.2": (-0.032, 0.036), "3.3": (0.032, 0.024), "3.4": (-0.032, 0.024),
    "4.1": (0.012, 0.058), "4.2": (-0.012, 0.058), "4.3": (0.032, 0.064), "4.4": (-0.032, 0.064),
    "4.5": (0.052, 0.058), "4.6": (-0.052, 0.058),
    "5.1": (0.05, -0.02), "5.2": (-0.05, -0.02), "5.3": (0.042, 0.0), "5.4": (-0.042, 0.0),
    "8.1": (0.0, -0.043), "8.2": (0.0, -0.058), "8.3": (0.025, -0.049), "8.4": (-0.025, -0.049),
    "8.5": (0.012, -0.044), "8.6": (-0.012, -0.044), "8.7": (0.012, -0.056), "8.8": (-0.012, -0.056),
    "9.1": (0.012, -0.022), "9.2": (-0.012, -0.022), "9.3": (0.0, -0.012),
}
FALLOFF_M, PLATEAU_M, REACH_M = 0.009, 0.010, 0.025
#: Above a brow's feature point the skin its key moves fades out between these heights (metres).
BROW_SKIN_M = (0.008, 0.03)
#: The feature points on each lip: their shape keys move their own side of the mouth's line only, so a
#: lip that moves does not drag the other along (the mouth opens between them).
UPPER_LIP_FDPS = ("2.2", "2.6", "2.7", "8.1", "8.5", "8.6")
LOWER_LIP_FDPS = ("2.3", "2.8", "2.9", "8.2", "8.7", "8.8")


def rig_faps() -> list[str]:
    """FAPs with a shape key on the rig: every FAP with a feature point on the face and an in-plane axis."""
    return [f.name for f in FAPS if f.fdp in FDP_XY and np.any(f.axis[:2]) and f.name in FAP_FULL_SCALE]


def _warp(u: np.ndarray, knots: list[tuple[float, float]]) -> np.ndarray:
    """A piecewise-linear monotone map of [0, 1] through (input, output) knots."""
    xs, ys = zip(*([(0.0, 0.0)] + knots + [(1.0, 1.0)]))
    return np.interp(u, xs, ys)


def _sphere(rows: int, cols: int, face_detail: bool = False):
    """A UV sphere of unit radius: points (V, 3), quads/triangles as (counts, indices).

    ``face_detail`` spends most rows and columns on the face (latitudes 50-158 degrees from the top,
    longitudes within 50 degrees of the front), where the nose, lips and eyes need them."""
    pts = [(0.0, 1.0, 0.0)]
    u_rows = np.arange(1, rows) / rows
    u_cols = np.arange(cols) / cols
    if face_detail:
        phis = np.pi * _warp(u_rows, [(0.12, 50 / 180), (0.88, 158 / 180)])
        # Longitude from the front (0) both ways: 60 % of the columns within 50 degrees of it.
        ths = 2 * np.pi * _warp(u_cols, [(0.3, 50 / 360), (0.7, 310 / 360)])
    else:
        phis, ths = np.pi * u_rows, 2 * np.pi * u_cols
    for phi in phis:
        for th in ths:
            pts.append((np.sin(phi) * np.sin(th), np.cos(phi), np.sin(phi) * np.cos(th)))
    pts.append((0.0, -1.0, 0.0))
    counts, idx = [], []
    for c in range(cols):
        counts.append(3)
        idx += [0, 1 + (c + 1) % cols, 1 + c]
    for r in range(rows - 2):
        for c in range(cols):
            a = 1 + r * cols + c
            b = 1 + r * cols + (c + 1) % cols
            counts.append(4)
            idx += [a, b, b + cols, a + cols]
    last = len(pts) - 1
    base = 1 + (rows - 2) * cols
    for c in range(cols):
        counts.append(3)
        idx += [last, base + c, base + (c + 1) % cols]
    return np.array(pts), np.array(counts), np.array(idx)


#: Colours (linear RGB) of the face's parts: skin, lips, brows, the mouth's inside; the eye's sclera,
#: iris and pupil.
COLOURS = {"skin": (0.80, 0.56, 0.43), "lips": (0.62, 0.22, 0.22), "brows": (0.18, 0.11, 0.07),
           "mouth": (0.08, 0.02, 0.02), "sclera": (0.92, 0.90, 0.88), "iris": (0.18, 0.28, 0.42),
           "pupil": (0.02, 0.02, 0.02)}
HEAD_PARTS = ("skin", "lips", "brows", "mouth")
EYE_PARTS = ("sclera", "iris", "pupil")
EYE_HOLE = (0.0115, 0.0062)           # the eye opening's half width and half height, metres
MOUTH_Y = -0.049
JAW_DIRECTION = np.array([0, -1.0, -0.15])      # down, and a little back (the jaw turns about its hinge)
IRIS_DEG, PUPIL_DEG = 33.0, 13.0      # angular radii on the eyeball


def _relief(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """How far the face stands out of the ellipsoid (metres, along +z) at (x, y): nose, brow ridge,
    lips with the mouth's line between them, chin, cheekbones."""
    g = lambda cx, cy, sx, sy: np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
    nose = 0.017 * g(0, -0.010, 0.008, 0.017) + 0.006 * g(0, 0.018, 0.006, 0.012)
    brows = 0.004 * (g(0.028, 0.052, 0.02, 0.007) + g(-0.028, 0.052, 0.02, 0.007))
    lips = 0.0045 * (g(0, MOUTH_Y + 0.0055, 0.019, 0.0035) + g(0, MOUTH_Y - 0.0065, 0.017, 0.004))
    line = -0.004 * g(0, MOUTH_Y, 0.021, 0.0012)
    chin = 0.008 * g(0, -0.086, 0.016, 0.011)
    cheeks = 0.003 * (g(0.045, -0.01, 0.015, 0.015) + g(-0.045, -0.01, 0.015, 0.015))
    return nose + brows + lips + line + chin + cheeks


#: The lips' outline: an ellipse about the mouth's line (half width, half height, metres).
LIPS_RADII = (0.024, 0.0105)
#: A brow: between BROW_Y (bottom) and its arched top, from BROW_X[0] to BROW_X[1] from the middle.
BROW_Y, BROW_X = 0.047, (0.008, 0.05)


#: How near the head's outline (in the ellipse's squared radius) a raised brow's skin may slide.
OUTLINE_MARGIN = 0.97


def _surface_z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The face's surface (metres, +z) at (x, y) on the front: the ellipsoid and its relief."""
    radial = (x / HEAD_RADII[0]) ** 2 + (y / HEAD_RADII[1]) ** 2
    return HEAD_RADII[2] * np.sqrt(np.clip(1 - radial, 0, None)) + _relief(x, y)


def _slid_over_skull(head: np.ndarray, dy: np.ndarray, front: np.ndarray) -> np.ndarray:
    """Offsets (V, 3) that move each point of ``head`` (V, 3) up by ``dy`` (V,) in the face's plane and
    onto the face's surface there (up and back, as skin slides over the skull), not straight up out
    of it. Near the head's outline a point goes only as far up as the outline (within
    :data:`OUTLINE_MARGIN`)."""
    x, y = head[:, 0], head[:, 1]
    top = HEAD_RADII[1] * np.sqrt(np.clip(OUTLINE_MARGIN - (x / HEAD_RADII[0]) ** 2, 0, None))
    dy = np.where(front, np.clip(dy, None, np.maximum(top - y, 0.0)), 0.0)
    dz = np.where(dy != 0, _surface_z(x, y + dy) - _surface_z(x, y), 0.0)
    return np.column_stack([np.zeros_like(dy), dy, dz])


def _brow_top(ax):
    """The brow's arched top (metres, y) at ``ax`` metres from the face's middle."""
    return 0.058 - 4.8 * (ax - 0.03) ** 2


def _part_of(x: float, y: float) -> int:
    """Index into :data:`HEAD_PARTS` of a head face whose centre is at (x, y) on the front."""
    if abs(y - (MOUTH_Y - 0.001)) < 0.0014 and abs(x) < 0.021:      # the row that opens with the jaw
        return HEAD_PARTS.index("mouth")
    if ((x / LIPS_RADII[0]) ** 2 + ((y - MOUTH_Y) / LIPS_RADII[1]) ** 2) < 1:
        return HEAD_PARTS.index("lips")
    if BROW_Y < y < 0.058 and BROW_X[0] < abs(x) < BROW_X[1] and y < _brow_top(abs(x)):
        return HEAD_PARTS.index("brows")
    return HEAD_PARTS.index("skin")


def _outline(part: str) -> np.ndarray:
    """(N, 2) points along the outline of the lips or of the face's left brow (x > 0), in order."""
    if part == "lips":
        a = np.linspace(0, 2 * np.pi, 721)
        return np.column_stack([LIPS_RADII[0] * np.cos(a), MOUTH_Y + LIPS_RADII[1] * np.sin(a)])
    xs = np.linspace(*BROW_X, 301)
    top = np.column_stack([xs, np.minimum(_brow_top(xs), 0.058)])
    ends = [np.column_stack([np.full(40, x), np.linspace(BROW_Y, min(_brow_top(x), 0.058), 40)])
            for x in BROW_X]
    return np.concatenate([top, np.column_stack([xs, np.full_like(xs, BROW_Y)]), *ends])


def _smooth_outlines(head: np.ndarray, faces: list[np.ndarray], parts: list[int]) -> None:
    """Move the vertices where lips or brows meet the skin onto the part's own outline (in place), so
    its edge follows the outline rather than the mesh's rows and columns in steps."""
    skin = HEAD_PARTS.index("skin")
    outside = {int(v) for f, p in zip(faces, parts) if p == skin for v in f}
    for part in ("lips", "brows"):
        k = HEAD_PARTS.index(part)
        inside = {int(v) for f, p in zip(faces, parts) if p == k for v in f}
        line = _outline(part)
        for v in sorted(inside & outside):
            if head[v, 2] <= 0:
                continue
            sx = 1.0 if (part == "lips" or head[v, 0] > 0) else -1.0
            xy = np.array([sx * head[v, 0], head[v, 1]])
            nearest = line[int(np.argmin(np.sum((line - xy) ** 2, axis=1)))]
            x_new, y_new = sx * nearest[0], nearest[1]
            head[v] = [x_new, y_new, _surface_z(np.array([x_new]), np.array([y_new]))[0]]


def _interpolating_weight(x, y, fdp: str, nodes: list[str], front) -> np.ndarray:
    """The weight (V,) of the key that moves feature point ``fdp``: 1 at that point, 0 at every other point
    of ``nodes`` (the rig's points that move along the same axis), so keys of neighbouring points add up to
    a smooth surface through what each point does instead of piling up where their falloffs overlap
    (Shepard's weights, inverse fourth power, among the points); fully on within :data:`PLATEAU_M` of
    the nearest point and fading by a Gaussian of :data:`FALLOFF_M` beyond, and by one of
    :data:`REACH_M` from its own point. The points of one lip do not reach across the mouth's line to
    the other's."""
    below, within = _below_mouth(x, y)

    def among(members: list[str]) -> np.ndarray:
        if fdp not in members:
            return np.zeros_like(x)
        at = np.array([FDP_XY[n] for n in members])
        d = np.hypot(x[:, None] - at[None, :, 0], y[:, None] - at[None, :, 1])        # (V, M)
        inverse = 1.0 / np.maximum(d, 1e-6) ** 4
        own = members.index(fdp)
        shepard = inverse[:, own] / inverse.sum(axis=1)
        # (Shepard's weights have long tails: a point's key would still move skin near a point far off.)
        reach = np.exp(-0.5 * (d[:, own] / REACH_M) ** 2)
        return shepard * reach * np.exp(-0.5 * (np.clip(d.min(axis=1) - PLATEAU_M, 0, None) / FALLOFF_M) ** 2)

    upper = [n for n in nodes if n not in LOWER_LIP_FDPS]
    lower = [n for n in nodes if n not in UPPER_LIP_FDPS]
    w = within * ((1 - below) * among(upper) + below * among(lower)) + (1 - within) * among(nodes)
    w = np.where(front, w, 0.0)
    w[w < 1e-2] = 0.0          # local deformation: sparse targets, small files
    return w


def _points_moving_along(axis: int) -> list[str]:
    """The rig's feature points that one of its FAP keys moves along ``axis`` (0: x, 1: y)."""
    return list(dict.fromkeys(FAP_BY_NAME[n].fdp for n in rig_faps() if FAP_BY_NAME[n].axis[axis] != 0))


def _below_mouth(x, y):
    """How much a point at (x, y) belongs to the lower lip's side of the mouth's line (0 above, 1 below),
    between the mouth's corners (no line beyond them)."""
    below = np.clip((MOUTH_Y - 0.0005 - y) / 0.0015, 0, 1)     # the opening's top row stays, its bottom moves
    within = np.clip((0.024 - np.abs(x)) / 0.004, 0, 1)
    return below, within


def _jaw_weight(x, y, fx, fy, front, carries_lower_lip: bool):
    """The jaw: everything below the mouth's line goes down with the chin, fading at the sides. As MPEG-4
    defines open_jaw (it "does not affect mouth opening": the lower lip has FAPs of its own), it carries
    the skin below the lower lip from nothing at the lip to all at the chin; ARKit's jawOpen carries the
    lower lip too."""
    if carries_lower_lip:
        down = np.clip((MOUTH_Y - 0.0005 - y) / 0.0015, 0, 1)
    else:
        top, chin = FDP_XY["8.2"][1], FDP_XY["2.1"][1]
        u = np.clip((top - y) / (top - chin), 0, 1)
        down = u * u * (3 - 2 * u)
    lateral = np.exp(-0.5 * (x / 0.03) ** 2) * (np.hypot(x - fx, y - fy) < 5.0 * FALLOFF_M)
    w = np.where(front, down * lateral, 0.0)
    w[w < 5e-3] = 0.0
    return w


def head_geometry() -> dict:
    """Everything both rig files are built from (USD axes, head-joint space for the head)."""
    unit, counts, idx = _sphere(72, 84, face_detail=True)
    head = unit * HEAD_RADII
    front = head[:, 2] > 0
    head[front, 2] += _relief(head[front, 0], head[front, 1])
    # Eye openings: the faces over each eyeball go, so the eye shows through and a lid can close on it.
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    keep, parts = [], []
    for f, (st, n) in enumerate(zip(starts, counts)):
        c = head[idx[st:st + n]].mean(axis=0)
        hole = c[2] > 0 and any(((c[0] - sx * EYE_OFFSET[0]) / EYE_HOLE[0]) ** 2
                                + ((c[1] - EYE_OFFSET[1]) / EYE_HOLE[1]) ** 2 < 1 for sx in (1, -1))
        if not hole:
            keep.append(f)
            parts.append(_part_of(c[0], c[1]) if c[2] > 0 else 0)
    counts_kept = counts[keep]
    idx_kept = np.concatenate([idx[starts[f]:starts[f] + counts[f]] for f in keep])
    # The rim of each opening onto its ellipse (on the skin), so the eye opening is smooth, not stepped.
    cut = np.ones(len(counts), bool)
    cut[keep] = False
    on_cut = np.zeros(len(head), bool)
    on_cut[np.concatenate([idx[starts[f]:starts[f] + counts[f]] for f in np.flatnonzero(cut)])] = True
    used = np.zeros(len(head), bool)
    used[idx_kept] = True
    for i in np.flatnonzero(on_cut & used & (head[:, 2] > 0)):
        sx = 1.0 if head[i, 0] > 0 else -1.0
        dx, dy = (head[i, 0] - sx * EYE_OFFSET[0]) / EYE_HOLE[0], (head[i, 1] - EYE_OFFSET[1]) / EYE_HOLE[1]
        r = np.hypot(dx, dy)
        if r > 0:
            x_new = sx * EYE_OFFSET[0] + dx / r * EYE_HOLE[0]
            y_new = EYE_OFFSET[1] + dy / r * EYE_HOLE[1]
            head[i] = [x_new, y_new, _surface_z(np.array([x_new]), np.array([y_new]))[0]]
    _smooth_outlines(head, [idx[starts[f]:starts[f] + counts[f]] for f in keep], parts)
    x, y = head[:, 0], head[:, 1]
    offsets = {}
    nodes = [_points_moving_along(0), _points_moving_along(1)]
    for name in rig_faps():
        fap = FAP_BY_NAME[name]
        fx, fy = FDP_XY[fap.fdp]
        amplitude = FAP_FULL_SCALE[name] * RIG_FAPU[fap.unit]
        if name == "open_jaw":
            offsets[name] = (_jaw_weight(x, y, fx, fy, front, carries_lower_lip=False)[:, None]
                             * JAW_DIRECTION * amplitude)
            continue
        if name.startswith("close_t_"):
            # The upper lid: at full value its rim comes down the eye opening's local height to meet the
            # lower rim (the opening is IRISD tall at its middle), sliding in front of the eyeball;
            # the skin above follows less and less.
            # The mesh's opening is cut along faces, so its rim lies up to a face outside the ideal
            # ellipse: the lid works on a slightly larger one, so that the corners close too.
            ex = EYE_OFFSET[0] * np.sign(fx)
            dx = (x - ex) / (EYE_HOLE[0] * 1.3)
            rim = EYE_OFFSET[1] + EYE_HOLE[1] * 1.15 * np.sqrt(np.clip(1 - dx ** 2, 0, 1))
            height = (rim - EYE_OFFSET[1]) / EYE_HOLE[1]                   # 1.15 at the middle
            above = np.exp(-0.5 * (np.clip(y - rim, 0, None) / 0.006) ** 2) * (y > EYE_OFFSET[1] - 0.0005)
            w = np.where(front & (np.abs(dx) < 1.0), height * above, 0.0)
            w[w < 5e-3] = 0.0
            offsets[name] = w[:, None] * np.array([0, -1.0, 0.22]) * amplitude
            continue
        w = _interpolating_weight(x, y, fap.fdp, nodes[int(np.flatnonzero(fap.axis[:2])[0])], front)
        if fap.fdp.startswith("4."):
            # The forehead above a brow follows it less and less and the scalp not at all: a raised
            # brow had lifted the top of the head's outline.
            u = np.clip((y - fy - BROW_SKIN_M[0]) / (BROW_SKIN_M[1] - BROW_SKIN_M[0]), 0, 1)
            w = w * (1 - u * u * (3 - 2 * u))
            # The skin slides over the skull (up and back), not straight up out of it: raised to full
            # scale, the forehead had stood out over the head's outline.
            offsets[name] = _slid_over_skull(head, w * fap.axis[1] * amplitude, front)
            continue
        offsets[name] = w[:, None] * fap.axis[None, :] * amplitude
    bidirectional = {n: FAP_BY_NAME[n].bidirectional for n in offsets}
    fap_keys = set(offsets)
    # The ARKit alias set: each ARKit shape is what the FAP keys show when the face shows that shape
    # alone: its sources at the preset's full scale for them (a sign of -1 is the FAP's opposite
    # direction), the points between filled in as an export fills them (mpeg4.fill_absent_faps: the
    # inner lips with the outer, a brow's middle with its ends) where no other ARKit shape moves them
    # that way (the upper lip's sides are mouthUpperUp's, not mouthShrugUpper's; a dimple, a difference
    # of two points, owns no direction), over the preset's sum of |sign| (its
    # weight when every source shows the shape: mouthLeft's two corners halve, browInnerUp's halves of
    # each brow add). jawOpen carries the lower lip (ARKit's lower-lip shapes are measured from it). So
    # --map arkit drives this rig as well.
    arkit_directions = frozenset((src, int(np.sign(sign))) for target, sources in _ARKIT.items()
                                 for src, sign in sources if target not in ARKIT_PLUS)
    for target, sources in _ARKIT.items():
        if "eyeLook" in target:         # eye looks are the eye bones' job on this rig
            continue
        if target == "jawOpen":
            fx, fy = FDP_XY[FAP_BY_NAME["open_jaw"].fdp]
            offsets[target] = (_jaw_weight(x, y, fx, fy, front, carries_lower_lip=True)[:, None]
                               * JAW_DIRECTION * FAP_FULL_SCALE["open_jaw"] * RIG_FAPU["MNS"])
        else:
            # (The FAPs a source is measured from are there, at rest, so they are not filled in.)
            values = {n: 0.0 for src, _ in sources for n, _ in arkit_plus(target, src)}
            values.update({src: np.sign(sign) * ARKIT_ON_THE_JAW.get(src, FAP_FULL_SCALE[src])
                           for src, sign in sources})
            shown = fill_absent_faps(FapValues(tuple(values), np.array([list(values.values())])),
                                     arkit_directions)
            total = sum(abs(sign) for _, sign in sources)
            parts_ = [v / FAP_FULL_SCALE[n] / total * offsets[n] for n, v in zip(shown.names, shown.values[0])
                      if n in fap_keys]
            if not parts_:
                continue
            offsets[target] = np.sum(parts_, axis=0)
        bidirectional[target] = False
    eye, e_counts, e_idx = _sphere(24, 32)
    e_starts = np.concatenate([[0], np.cumsum(e_counts)[:-1]])
    # Iris and pupil by each face's angle from the sphere's pole (+y), which is then turned to the
    # front (+z, a rotation about x).
    centres = np.array([eye[e_idx[st:st + n]].mean(axis=0) for st, n in zip(e_starts, e_counts)])
    polar = np.rad2deg(np.arccos(np.clip(centres[:, 1] / np.linalg.norm(centres, axis=1), -1, 1)))
    eye_parts = np.where(polar < PUPIL_DEG, 2, np.where(polar < IRIS_DEG, 1, 0))
    eye = np.stack([eye[:, 0], -eye[:, 2], eye[:, 1]], axis=1)
    return {"head_points": head, "counts": counts_kept, "indices": idx_kept, "offsets": offsets,
            "head_parts": np.array(parts), "eye_parts": eye_parts,
            "eye_points": eye * EYE_RADIUS, "eye_counts": e_counts, "eye_indices": e_idx,
            "bidirectional": bidirectional}


def write_usd_rig(path: Path) -> Path:
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    g = head_geometry()
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, "/Face")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Face/Skel")
    joints = ["head", "head/eye_L", "head/eye_R"]
    skel.CreateJointsAttr(joints)
    eye_r = EYE_OFFSET * [-1, 1, 1]
    local = [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*HEAD_CENTRE)),
             Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*EYE_OFFSET)),
             Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*eye_r))]
    world = [local[0], local[1] * local[0], local[2] * local[0]]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(local))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(world))

    def mesh(path_, points_world, counts, indices, joint, parts, names):
        m = UsdGeom.Mesh.Define(stage, path_)
        colours = np.array([COLOURS[names[k]] for k in parts], dtype=np.float32)     # one per face
        m.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform).Set(Vt.Vec3fArray.FromNumpy(colours))
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points_world.astype(np.float32)))
        m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
        m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        lo, hi = points_world.min(axis=0), points_world.max(axis=0)
        m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]))
        binding = UsdSkel.BindingAPI.Apply(m.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([joint]))
        binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
        return m, binding

    head, binding = mesh("/Face/Head", g["head_points"] + HEAD_CENTRE, g["counts"], g["indices"], 0,
                         g["head_parts"], HEAD_PARTS)
    names = list(g["offsets"])
    targets = []
    for name in names:
        shape = UsdSkel.BlendShape.Define(stage, head.GetPath().AppendChild(name))
        moved = np.flatnonzero(np.abs(g["offsets"][name]).max(axis=1) > 0)      # sparse targets
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(g["offsets"][name][moved].astype(np.float32)))
        shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moved.astype(np.int32)))
        targets.append(shape.GetPath())
    binding.CreateBlendShapesAttr(names)
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    mesh("/Face/Eye_L", g["eye_points"] + HEAD_CENTRE + EYE_OFFSET, g["eye_counts"], g["eye_indices"], 1,
         g["eye_parts"], EYE_PARTS)
    mesh("/Face/Eye_R", g["eye_points"] + HEAD_CENTRE + eye_r, g["eye_counts"], g["eye_indices"], 2,
         g["eye_parts"], EYE_PARTS)
    stage.GetRootLayer().Save()
    return path


def usd_to_blender(p: np.ndarray) -> np.ndarray:
    """USD (Y up, face along +z) -> Blender (Z up, face along -y)."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def write_blend_rig(path: Path) -> Path:
    import bpy

    g = head_geometry()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0      # no .blend1 backup beside the rig
    scene = bpy.context.scene

    def make_mesh(name, points, counts, indices, parts, part_names):
        me = bpy.data.meshes.new(name)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        me.vertices.add(len(points))
        me.vertices.foreach_set("co", usd_to_blender(points).ravel())
        me.loops.add(len(indices))
        me.loops.foreach_set("vertex_index", indices)
        me.polygons.add(len(counts))
        me.polygons.foreach_set("loop_start", starts)
        me.polygons.foreach_set("loop_total", counts)
        for part in part_names:
            mat = bpy.data.materials.get(part) or bpy.data.materials.new(part)
            mat.diffuse_color = (*COLOURS[part], 1.0)              # what the viewport's Solid mode shows
            me.materials.append(mat)
        me.polygons.foreach_set("material_index", np.asarray(parts, dtype=np.int32))
        me.update()
        me.validate()
        ob = bpy.data.objects.new(name, me)
        scene.collection.objects.link(ob)
        return ob

    arm_data = bpy.data.armatures.new("FaceRig")
    arm = bpy.data.objects.new("FaceRig", arm_data)
    scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    centre = usd_to_blender(HEAD_CENTRE)
    bones = {"head": (centre, centre + [0, 0, 0.12])}
    for side, sign in (("eye_L", 1), ("eye_R", -1)):
        pos = usd_to_blender(HEAD_CENTRE + EYE_OFFSET * [sign, 1, 1])
        bones[side] = (pos, pos + [0, -0.03, 0])          # eye bones point forward (-y)
    for name, (head_pt, tail_pt) in bones.items():
        b = arm_data.edit_bones.new(name)
        b.head, b.tail = head_pt, tail_pt
    for side in ("eye_L", "eye_R"):
        arm_data.edit_bones[side].parent = arm_data.edit_bones["head"]
    bpy.ops.object.mode_set(mode="OBJECT")

    head = make_mesh("Head", g["head_points"] + HEAD_CENTRE, g["counts"], g["indices"], g["head_parts"],
                     HEAD_PARTS)
    head.parent, head.parent_type, head.parent_bone = arm, "BONE", "head"
    head.matrix_parent_inverse = (arm.matrix_world @ arm.pose.bones["head"].matrix
                                  @ _translation(0, arm_data.bones["head"].length, 0)).inverted()
    head.shape_key_add(name="Basis", from_mix=False)
    basis = usd_to_blender(g["head_points"] + HEAD_CENTRE)
    for name, off in g["offsets"].items():
        kb = head.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", (basis + usd_to_blender(off)).ravel())
        kb.slider_min = -1.0 if g["bidirectional"][name] else 0.0
        kb.value = 0.0            # new keys come at 1.0: the rig must open at rest, every shape off
    for side, sign in (("eye_L", 1), ("eye_R", -1)):
        eye = make_mesh(side.replace("eye", "Eye"), g["eye_points"] + HEAD_CENTRE + EYE_OFFSET * [sign, 1, 1],
                        g["eye_counts"], g["eye_indices"], g["eye_parts"], EYE_PARTS)
        eye.parent, eye.parent_type, eye.parent_bone = arm, "BONE", side
        eye.matrix_parent_inverse = (arm.matrix_world @ arm.pose.bones[side].matrix
                                     @ _translation(0, arm_data.bones[side].length, 0)).inverted()
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    return path


def _translation(x, y, z):
    import mathutils

    return mathutils.Matrix.Translation((x, y, z))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(Path(__file__).resolve().parent), help="output folder")
    parser.add_argument("--usd-only", action="store_true", help="skip the .blend (no bpy needed)")
    args = parser.parse_args()
    out = Path(args.output)
    print(f"wrote {write_usd_rig(out / 'head_rig.usda')}")
    if not args.usd_only:
        print(f"wrote {write_blend_rig(out / 'head_rig.blend')}")


if __name__ == "__main__":
    main()
