"""The demo: the whole pipeline on the shipped example, every output checked for content."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap2anim.cli import main
from mocap2anim.frames import open_frames
from mocap2anim.take import load_take


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "-o", str(out), "--force"]) == 0
    return out


def test_take_has_every_tracker_and_good_accuracy(demo):
    take = load_take(demo / "take.json")
    assert (take.frame_count == 120 and take.head is not None and take.markers is not None
            and take.pupils is not None)
    assert take.head.valid.mean() > 0.95 and take.markers.visible.mean() > 0.99
    text = (demo / "summary.txt").read_text()
    for what in ("head rotation (fiducial)", "facial markers", "pupils", "gaze (exported", "FAPs against"):
        assert what in text, what


def test_demo_summary_agrees_with_the_rendered_truth(tmp_path):
    """The README's demo figures (the example is a 3D render with known head, face, eyes and blinks),
    with the margins stated here."""
    from mocap2anim.demo import run_demo

    a = run_demo(tmp_path / "d", progress=False).accuracy
    assert a["head_found"] == 1.0
    assert a["head_median_deg"] <= 0.3                   # README 0.18 deg (the aim: 0.5)
    assert a["head_keyed_median_deg"] <= 0.5 and a["head_keyed_max_deg"] <= 1.3    # README 0.36, 0.8 deg
    assert a["markers_median_px"] <= 1.2                 # README 0.89 px
    assert a["pupils_within_005"] >= 0.9                 # README 96 %
    assert a["blink_recall"] >= 0.95 and a["blink_precision"] >= 0.95    # README 100 %, 100 %
    assert a["gaze_median_deg"] <= 2.0                   # README 1.2 deg (the aim: 3)
    corr = a["fap_correlation"]
    assert len(corr) >= 9 and min(corr.values()) >= 0.93  # README 0.98..1.00 (the aim: 0.9)


def test_usd_validates_and_carries_the_animation(demo):
    from pxr import Usd, UsdSkel

    from mocap2anim.export.usd import validate_stage

    assert validate_stage(demo / "demo.usda") == []
    stage = Usd.Stage.Open(str(demo / "demo.usda"))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Face/Anim"))
    names = list(anim.GetBlendShapesAttr().Get())
    assert "open_jaw" in names and stage.GetTimeCodesPerSecond() == 24
    jaw = [anim.GetBlendShapeWeightsAttr().Get(t)[names.index("open_jaw")] for t in range(1, 97)]
    assert max(jaw) > 0.3 and min(jaw) < 0.05                # the jaw opens and closes
    assert stage.GetPrimAtPath("/Face/Head").IsValid()       # plays on its own: the rig is in it


def test_blend_loads_with_keys(demo):
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.open_mainfile(filepath=str(demo / "demo.blend"))
    key = bpy.data.objects["Head"].data.shape_keys
    assert key.animation_data is not None and key.animation_data.action is not None
    scene = bpy.context.scene
    assert (scene.render.fps, scene.frame_start, scene.frame_end) == (24, 1, 96)


def test_blend_plays_the_sound_in_step_and_shows_the_reference(demo):
    """The example's sound has a tone as each blink begins (the truth's onsets): in demo.blend each tone
    starts on the key of its blink, and the reference video sits behind the camera from frame 1."""
    import wave

    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.open_mainfile(filepath=str(demo / "demo.blend"))
    scene = bpy.context.scene
    strips = {s.type: s for s in scene.sequence_editor.strips}
    wav = Path(bpy.path.abspath(strips["SOUND"].sound.filepath))
    with wave.open(str(wav)) as w:
        rate, x = w.getframerate(), np.frombuffer(w.readframes(w.getnframes()), "<i2")
    loud = np.flatnonzero(np.abs(x) > 3000)
    onsets = (loud[np.concatenate([[True], np.diff(loud) > rate // 10])] / rate)  # first loud sample of each
    tone_frames = strips["SOUND"].frame_start + onsets * 24
    truth = json.loads((Path(__file__).resolve().parents[1] / "examples/demo/truth.json").read_text())
    t, shut = np.array(truth["time_s"]), np.array(truth["blink"], bool)
    blink_frames = 1 + t[np.flatnonzero(shut[1:] & ~shut[:-1]) + 1] * 24
    assert len(tone_frames) == len(blink_frames) == 3
    np.testing.assert_allclose(tone_frames, blink_frames, atol=0.1)     # within a tenth of a frame (4 ms)
    assert strips["MOVIE"].frame_start == 1 and strips["MOVIE"].frame_duration == 96
    bg = scene.camera.data.background_images[0]
    assert scene.camera.data.show_background_images and bg.clip.frame_start == 1
    # A render of demo.blend is the rig, not the reference movie in its sequencer.
    from mocap2anim.frames import open_frames

    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 640, 480, 25
    scene.frame_set(30)
    scene.render.filepath = str(demo / "frame30.png")
    bpy.ops.render.render(write_still=True)
    rendered = cv2.imread(str(demo / "frame30.png")).astype(float)
    with open_frames(demo / "demo.reference.mp4") as src:
        movie = [f.image for f in src][29]
    assert np.abs(rendered - cv2.resize(movie, (160, 120)).astype(float)).mean() > 30


def test_overlay_video_and_curves(demo):
    with open_frames(demo / "overlay.mp4") as src:
        frames = [f for f in src]
    assert len(frames) == 120
    take = load_take(demo / "take.json")
    np.testing.assert_allclose([f.time_s for f in frames], take.time_s, atol=1e-4)
    # The overlay differs from the source where it draws (labels, axes, pupils).
    with open_frames(take.source.uri) as src:
        source = next(iter(src)).image
    assert np.abs(frames[0].image.astype(int) - source.astype(int)).mean() > 0.5
    png = cv2.imread(str(demo / "curves.png"))
    assert png is not None and png.shape[0] > 500 and png.std() > 10


def test_demo_refuses_to_overwrite(demo, capsys):
    assert main(["demo", "-o", str(demo)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_plot_and_overlay_commands(demo, tmp_path, capsys):
    assert main(["plot", str(demo / "take.json"), "-o", str(tmp_path / "c.png")]) == 0
    assert cv2.imread(str(tmp_path / "c.png")) is not None
