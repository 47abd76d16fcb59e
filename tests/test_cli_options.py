"""Command-line options that change what a user gets, each checked on the rendered performer (3D truth):
``track --overlay``, ``--face-labels``, ``--marker-mode``; ``export --smooth``, ``--map arkit``; and the
seed's SAD eye matching."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import render3d  # noqa: E402

from mocap2anim.cli import main  # noqa: E402
from mocap2anim.frames import open_frames  # noqa: E402
from mocap2anim.take import load_take  # noqa: E402


@pytest.fixture(scope="module")
def clip(request):
    c = render3d.cached_clip(request.config.cache.mkdir("render3d"), "performer")
    folder = c.video.parent
    return c, render3d.write_layout(folder / "layout.json"), render3d.write_camera(folder / "camera.json")


def _track(clip, tmp_path, *extra, name="take.json"):
    c, layout, camera = clip
    out = tmp_path / name
    args = ["track", str(c.video), "--head", "fiducial", "--camera", str(camera), "--marker-size-m",
            str(render3d.TAG_M), "--face-markers", str(layout), "-o", str(out), *extra]
    assert main(args) == 0
    return load_take(out)


@pytest.fixture(scope="module")
def take_and_overlay(clip, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("track")
    take = _track(clip, tmp, "--pupils", "--overlay", str(tmp / "overlay.mp4"))
    return take, tmp / "overlay.mp4", tmp


def test_overlay_has_every_frame_on_the_source_clock_and_draws_on_the_markers(clip, take_and_overlay):
    c, _, _ = clip
    take, overlay, _ = take_and_overlay
    with open_frames(overlay) as ov, open_frames(c.video) as src:
        pairs = [(o, s) for o, s in zip(ov, src)]
    assert len(pairs) == take.frame_count == len(c.truth["time_s"])
    np.testing.assert_allclose([o.time_s for o, _ in pairs], take.time_s, atol=1e-4)
    drawn, untouched = [], []
    for k in (0, 45, 89):
        o, s = (p.image.astype(int) for p in pairs[k])
        for x, y in np.array(c.truth["markers_px"][k]):
            r0, c0 = int(round(y)), int(round(x))
            ring = np.abs(o[r0 - 9:r0 + 10, c0 - 9:c0 + 10] - s[r0 - 9:r0 + 10, c0 - 9:c0 + 10]).mean()
            drawn.append(ring)
        untouched.append(np.abs(o[300:340, 520:600] - s[300:340, 520:600]).mean())   # background, right
    assert np.median(drawn) > 8 and max(untouched) < 3, (np.median(drawn), max(untouched))


def test_face_labels_override_the_layout_fit(clip, tmp_path):
    """Hand labels of the first frame name the markers: labels with two brow markers swapped give
    tracks swapped against the truth (the layout's fit alone gets them right)."""
    c, _, _ = clip
    names = c.truth["marker_fdps"]
    first = np.array(c.truth["markers_px"][0])
    labels = {f: [round(float(x), 1), round(float(y), 1)] for f, (x, y) in zip(names, first)}
    labels["4.1"], labels["4.2"] = labels["4.2"], labels["4.1"]
    (tmp_path / "labels.json").write_text(json.dumps(labels))
    take = _track(clip, tmp_path, "--face-labels", str(tmp_path / "labels.json"))
    truth = np.array(c.truth["markers_px"])
    i, j = names.index("4.1"), names.index("4.2")
    assert np.nanmedian(np.linalg.norm(take.markers.xy_px[:, i] - truth[:, j], axis=1)) < 1.5
    assert np.nanmedian(np.linalg.norm(take.markers.xy_px[:, j] - truth[:, i], axis=1)) < 1.5


def test_marker_mode_colour_is_the_layouts_own_and_a_wrong_mode_is_one_error_line(clip, take_and_overlay,
                                                                                 tmp_path, capsys):
    take, _, _ = take_and_overlay
    explicit = _track(clip, tmp_path, "--marker-mode", "colour", "--pupils")
    np.testing.assert_array_equal(explicit.markers.xy_px, take.markers.xy_px)
    c, layout, camera = clip
    with pytest.raises(SystemExit) as exc:
        main(["track", str(c.video), "--face-markers", str(layout), "--marker-mode", "infrared",
              "-o", str(tmp_path / "x.json")])
    assert exc.value.code == 2 and not (tmp_path / "x.json").exists()


def _blend_curve(path, key_name, frames):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    keys = bpy.data.objects["Head"].data.shape_keys
    bag = keys.animation_data.action.layers[0].strips[0].channelbag(keys.animation_data.action_slot)
    fc = bag.fcurves.find(f'key_blocks["{key_name}"].value')
    assert fc is not None, key_name
    return np.array([fc.evaluate(1 + k) for k in range(frames)])


def test_export_smooth_and_map_arkit_on_the_sample_rig(clip, take_and_overlay):
    """--map arkit keys the ARKit names of the sample rig (jawOpen follows the rendered jaw); --smooth
    takes out frame-to-frame jitter without losing the motion."""
    from pathlib import Path

    c, _, _ = clip
    _, _, tmp = take_and_overlay
    rig = Path(__file__).resolve().parents[1] / "rigs" / "head_rig.blend"
    n = len(c.truth["time_s"])
    jaw = np.array(c.truth["faps"]["open_jaw"])
    curves = {}
    for label, extra in (("plain", []), ("smooth", ["--smooth", "3"]), ("arkit", ["--map", "arkit"])):
        out = tmp / f"{label}.blend"
        assert main(["export", str(tmp / "take.json"), "-o", str(out), "--fps", "30", "--rig", str(rig),
                     "--force", *extra]) == 0
        curves[label] = _blend_curve(out, "jawOpen" if label == "arkit" else "open_jaw", n)
    assert np.corrcoef(curves["arkit"], jaw)[0, 1] > 0.9
    for label in ("plain", "smooth"):
        assert np.corrcoef(curves[label], jaw)[0, 1] > 0.9, label
    jitter = {k: np.abs(np.diff(v, 2)).mean() for k, v in curves.items()}
    assert jitter["smooth"] < 0.6 * jitter["plain"], jitter


def test_seed_sad_eye_matching_finds_the_pattern_where_it_is():
    """The seed's eq. 3.15: the window with the minimum sum of absolute differences to the eye pattern."""
    import cv2

    from mocap2anim.eyes.pupils import EYE_PATTERN, match_eye

    rng = np.random.default_rng(3)
    grey = rng.integers(90, 200, (120, 160)).astype(np.uint8)
    pattern = cv2.resize(EYE_PATTERN, (40, 20), interpolation=cv2.INTER_AREA)
    grey[57:77, 83:123] = pattern
    assert match_eye(grey, (60, 40, 90, 60), 40.0, "sad")[:2] == (83, 57)
