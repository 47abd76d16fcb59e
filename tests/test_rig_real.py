"""The three-marker head rig in real places: 3D renders on real photographs (``synth_rig_scenes``).

The scenes use a head path (seed 11) that the tracker was not tuned on (``bench/markers.py`` and
development used seed 7). Per condition: how many frames with all three markers visible and apart
are posed, how many frames are posed wrong (more than 5 deg off: a defect, where a lost frame is
data), and the per-axis accuracy. ``python bench/markers.py --scenes`` prints the same table.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from rig_eval import score_rig
from synth_rig_scenes import CONDITIONS, render_rig_clip

FRAMES = 72
SEED = 11
#: Posed share of the eligible frames, per condition (measured on this material, with a margin).
MIN_POSED = {"easy": 0.99, "clutter": 0.55, "skin": 0.8, "orange_ball": 0.85, "dip": 0.99, "blur": 0.4,
             "hand": 0.8, "merge": 0.95, "distortion": 0.99}
#: The README's figures for markers3 over the posed frames of every condition.
MEDIAN_DEG, P95_DEG = 0.5, 1.5


def _cache(request, tmp_path_factory) -> Path:
    return (Path(str(request.config.cache.mkdir("rig_scenes"))) if getattr(request.config, "cache", None)
            else tmp_path_factory.mktemp("rig_scenes"))


def _clip_and_frames(cache: Path, condition: str, frames: int, quality: int = 80):
    """One condition rendered (cached across runs in pytest's cache) and its frames compressed."""
    path = cache / f"{condition}_{SEED}_{frames}.pkl"
    if path.exists():
        clip = pickle.loads(path.read_bytes())
    else:
        clip = render_rig_clip(condition, n=frames, seed=SEED)
        path.write_bytes(pickle.dumps(clip))
    # Compression artefacts, deterministically: JPEG per frame (x264's output differs from run to
    # run by a few levels, and the tracker's margins must not depend on that luck).
    return clip, [cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, quality])[1],
                               cv2.IMREAD_COLOR) for f in clip.frames]


@pytest.fixture(scope="module")
def scores(request, tmp_path_factory):
    """Render each condition, compress it, track it."""
    cache = _cache(request, tmp_path_factory)
    out = {}
    for condition in CONDITIONS:
        clip, frames = _clip_and_frames(cache, condition, FRAMES)
        out[condition] = {m: score_rig(clip, frames, m) for m in ("markers3", "markers3-approx")}
    print()
    for condition in CONDITIONS:
        for s in out[condition].values():
            print(s.line())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("condition", [c for c in CONDITIONS if c != "blur"])
def test_no_frame_is_posed_wrong(scores, condition):
    for method in ("markers3", "markers3-approx"):
        assert scores[condition][method].wrong == 0, scores[condition][method].line()


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["blur", "clutter", "orange_ball"])
def test_no_frame_is_posed_wrong_under_heavy_compression(request, tmp_path_factory, condition):
    """JPEG at quality 40 (blocky blobs, bleeding colour): 14 frames of these three were posed 25-85 deg
    wrong (labels swapped on a blurred acquisition or re-acquisition, an orange ball or a dull blob of
    clutter taken for a marker far from its prediction); none may be."""
    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), condition, FRAMES, quality=40)
    s = score_rig(clip, frames, "markers3")
    print(s.line())
    assert s.wrong == 0, s.line()
    assert s.posed_rate >= 0.25, s.line()


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="heavy motion blur over a same-hue background (espresso crema): a "
                                       "front marker acquired as a side one while its blob still looks "
                                       "round; see README, where it breaks")
def test_no_frame_is_posed_wrong_under_heavy_blur(scores):
    assert scores["blur"]["markers3"].wrong == 0


@pytest.mark.slow
@pytest.mark.parametrize("condition", CONDITIONS)
def test_markers_are_posed_where_visible(scores, condition):
    s = scores[condition]["markers3"]
    assert s.posed_rate >= MIN_POSED[condition], s.line()


@pytest.mark.slow
def test_accuracy_against_3d_truth(scores):
    for condition in CONDITIONS:
        if condition == "blur":
            continue
        s = scores[condition]["markers3"]
        assert np.all(s.median_deg <= MEDIAN_DEG), s.line()
        assert np.all(s.p95_deg <= P95_DEG), s.line()
    # The seed's approximation picks the same triples; its error is its own model's (yaw worst).
    approx = scores["easy"]["markers3-approx"]
    assert approx.median_deg[1] > 5 * scores["easy"]["markers3"].median_deg[1]


@pytest.mark.slow
def test_a_fast_turn_through_merged_markers_is_never_posed_wrong(request, tmp_path_factory):
    """The yaw sweep to +-80 deg in 60 frames, up to 8.4 deg a frame (a quick look over the shoulder):
    the front marker passes a side one at speed. Found again after the merge, the markers keep the
    motion they had (was: no velocity, so the next frame's search window fitted the triple with front
    and side swapped, and 19 frames were posed 20-100 deg wrong)."""
    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), "merge", 60)
    s = score_rig(clip, frames, "markers3")
    assert s.wrong == 0 and s.posed_rate >= 0.75, s.line()             # measured 81 %: lost while merging
