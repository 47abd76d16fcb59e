"""The frame source on footage as it comes from real cameras: AVI with B-frames, phone rotation,
interlaced video, damaged files, takes whose timestamps go backwards.

The clips are written here with PyAV directly (not with the code under test); their truth is what was
written: the number drawn into each picture, the time it was given, the rotation the file declares.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from fractions import Fraction

import av
import cv2
import numpy as np
import pytest

from conftest import code_image, read_code
from mocap2anim.cli import main
from mocap2anim.frames import open_frames
from mocap2anim.markers.segment import MarkerClass, MarkerRange, segment
from mocap2anim.take import load_take, save_take, take_from_dict, take_to_dict

ORANGE = MarkerClass("disc", 1, MarkerRange(5, 25, 120, 255, 120, 255), min_area_px=4, max_area_px=5000)
#: Centroid of an anti-aliased disc through H.264 at crf 16.
CENTROID_TOL_PX = 0.5


def _encode(path, images, fps, codec="libx264", fmt=None, times=None, **setup):
    """Write BGR ``images`` with PyAV; ``setup`` may set max_b_frames, codec_tag, options, rotation."""
    fps = Fraction(fps)
    container = av.open(str(path), mode="w", format=fmt)
    stream = None
    tb = Fraction(1, 90000) if times is not None else 1 / fps
    for k, image in enumerate(images):
        if stream is None:
            stream = container.add_stream(codec, rate=fps)
            stream.height, stream.width = image.shape[:2]
            stream.pix_fmt = "yuv420p"
            ctx = stream.codec_context
            ctx.time_base = tb
            if "max_b_frames" in setup:
                ctx.max_b_frames = setup["max_b_frames"]
            if "codec_tag" in setup:
                ctx.codec_tag = setup["codec_tag"]
            if codec == "mpeg4":
                ctx.bit_rate = 3_000_000
            ctx.options = dict(setup.get("options", {}))
            if "rotation" in setup:
                stream.set_display_rotation(setup["rotation"])
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        t = Fraction(k) / fps if times is None else Fraction(times[k]).limit_denominator(90000)
        frame.pts = int(round(t / tb))
        frame.time_base = tb
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path


def _read(path, **kw):
    with open_frames(path, **kw) as src:
        frames = list(src)
    return src, frames


def _usd_key_times(take_path, out, fps="24"):
    """Export a take to USD and return the time codes of its head-joint keys."""
    from pxr import Usd, UsdSkel

    assert main(["export", str(take_path), "-o", str(out), "--fps", fps]) == 0
    stage = Usd.Stage.Open(str(out))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    return np.array(anim.GetRotationsAttr().GetTimeSamples()), stage


# --------------------------------------------------------------------------------------------------
# AVI with B-frames: the container stores one decode time per chunk.

@pytest.mark.parametrize("b_frames,tag", [(2, None), (3, "XVID"), (2, "DIVX"), (0, None)])
def test_avi_with_b_frames_has_display_order_times_and_pictures(tmp_path, b_frames, tag):
    n, fps = 90, 25
    setup = {"max_b_frames": b_frames} | ({"codec_tag": tag} if tag else {})
    path = _encode(tmp_path / "bframes.avi", (code_image(k) for k in range(n)), fps, codec="mpeg4", **setup)
    src, frames = _read(path)
    assert len(frames) == n
    assert [read_code(f.image) for f in frames] == list(range(n))          # pictures never reordered
    t = np.array([f.time_s for f in frames])
    assert (np.diff(t) > 0).all()
    np.testing.assert_allclose(t, np.arange(n) / fps, atol=1e-3)           # picture k at k / fps
    assert src.timestamps == "dts-reordered"


def test_avi_with_b_frames_through_track_and_export(tmp_path):
    n, fps = 60, 25
    path = _encode(tmp_path / "bframes.avi", (code_image(k) for k in range(n)), fps, codec="mpeg4",
                   max_b_frames=2)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(take_path)]) == 0
    take = load_take(take_path)
    assert take.source.timing.clean and take.source.timestamps == "dts-reordered"
    np.testing.assert_allclose(take.time_s, np.arange(n) / fps, atol=1e-3)
    times, stage = _usd_key_times(take_path, tmp_path / "anim.usda")
    # One key per output frame, contiguous: 24 fps frames from the first timestamp to the last.
    np.testing.assert_array_equal(times, np.arange(1, int(np.floor(take.duration_s * 24 + 1e-9)) + 2))


# --------------------------------------------------------------------------------------------------
# Display rotation (phones).

def _upright_scene(k: int, width: int = 64, height: int = 96) -> tuple[np.ndarray, tuple[float, float]]:
    """A portrait picture: an arrow pointing up, a red top-left corner, an orange disc at a known place."""
    image = np.full((height, width, 3), 40, dtype=np.uint8)
    cv2.arrowedLine(image, (width // 2, height - 10), (width // 2, 10), (255, 255, 255), 4, tipLength=0.35)
    image[:10, :10] = (0, 0, 255)
    x, y = 14.0 + k * 1.5, 60.0 - k
    cv2.circle(image, (int(round(x * 16)), int(round(y * 16))), 5 * 16, (0, 140, 255), -1, cv2.LINE_AA,
               shift=4)
    return image, (x, y)


#: Stored pixels for a display that turns them counter-clockwise by the key (cv2's own rotations).
_STORE = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


def _arrow_points_up(image: np.ndarray) -> bool:
    white = image.min(axis=2) > 200
    rows = np.flatnonzero(white.any(axis=1))
    cols = np.flatnonzero(white.any(axis=0))
    tall = np.ptp(rows) > 1.5 * np.ptp(cols)
    top, bottom = white[rows[0]:rows[0] + 12].sum(), white[rows[-1] - 11:rows[-1] + 1].sum()
    return bool(tall and top > 1.5 * bottom)      # the head is wider than the tail


@pytest.mark.parametrize("suffix", [".mp4", ".mov"])
@pytest.mark.parametrize("rotation", [90, 180, 270])
def test_phone_rotation_gives_upright_pictures_and_coordinates(tmp_path, rotation, suffix):
    scenes = [_upright_scene(k) for k in range(12)]
    stored = [cv2.rotate(img, _STORE[rotation]) for img, _ in scenes]
    path = _encode(tmp_path / f"phone{suffix}", stored, 30, options={"crf": "16"}, rotation=rotation)
    src, frames = _read(path)
    assert src.rotation_deg == src.display_rotation_deg == rotation
    assert (src.width_px, src.height_px) == (64, 96)
    for frame, (upright, (x, y)) in zip(frames, scenes):
        assert frame.image.shape == upright.shape
        assert _arrow_points_up(frame.image)
        assert frame.image[:8, :8, 2].mean() > 180 and frame.image[:8, :8, :2].mean() < 80   # red top-left
        blobs = segment(frame.image, ORANGE, "colour")
        np.testing.assert_allclose(blobs.xy_px[0], (x, y), atol=CENTROID_TOL_PX)
    # --no-autorotate: the stored pixels, and the source says what it did not apply.
    src, frames = _read(path, autorotate=False)
    assert src.rotation_deg == 0 and src.display_rotation_deg == rotation
    assert frames[0].image.shape == stored[0].shape
    assert np.abs(frames[0].image.astype(int) - stored[0]).mean() < 4


def test_phone_rotation_through_track_info_and_export(tmp_path, capsys):
    scenes = [_upright_scene(k) for k in range(20)]
    path = _encode(tmp_path / "phone.mp4", [cv2.rotate(img, _STORE[90]) for img, _ in scenes], 30,
                   options={"crf": "16"}, rotation=90)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(take_path)]) == 0
    take = load_take(take_path)
    assert take.source.rotation_deg == 90 and (take.source.width_px, take.source.height_px) == (64, 96)
    capsys.readouterr()
    assert main(["info", str(take_path)]) == 0
    assert "rotated 90 deg" in capsys.readouterr().out
    times, _ = _usd_key_times(take_path, tmp_path / "anim.usda")
    assert (np.diff(times) == 1).all() and times[0] == 1


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="Debian's ffmpeg is not installed")
@pytest.mark.parametrize("rotation", [90, 270])
def test_rotation_agrees_with_ffmpeg(tmp_path, rotation):
    """An independent referee where it is installed: ffmpeg's own autorotation."""
    scenes = [_upright_scene(k) for k in range(3)]
    path = _encode(tmp_path / "phone.mp4", [cv2.rotate(img, _STORE[rotation]) for img, _ in scenes], 30,
                   options={"crf": "16"}, rotation=rotation)
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", str(path), "-frames:v", "1", str(tmp_path
                                                                                          / "f.png")],
                   check=True)
    _, frames = _read(path)
    np.testing.assert_array_equal(frames[0].image, cv2.imread(str(tmp_path / "f.png")))


# --------------------------------------------------------------------------------------------------
# Interlaced video: each field sampled at its own time.

FIELD_SPEED_PX = (5.0, 1.0)       # disc motion per field: fast, as a head turn or a blink


def _interlaced_clip(path, n: int = 24, fps: int = 25):
    """Bottom-field-first 50i, like DV: odd lines at t = k/fps, even lines half a frame later.

    (PyAV's frames carry no top-field-first flag, so libx264 marks every frame bottom-field-first.)
    """
    def at(field: int):
        image = np.full((144, 320, 3), 50, dtype=np.uint8)
        x, y = 30 + FIELD_SPEED_PX[0] * field, 60 + FIELD_SPEED_PX[1] * field
        cv2.circle(image, (int(round(x * 16)), int(round(y * 16))), 7 * 16, (0, 140, 255), -1, cv2.LINE_AA,
                   shift=4)
        return image, (x, y)

    images, truth = [], []
    for k in range(n):
        first, xy_first = at(2 * k)
        second, xy_second = at(2 * k + 1)
        frame = second.copy()
        frame[1::2] = first[1::2]
        images.append(frame)
        truth += [xy_first, xy_second]
    _encode(path, images, fps, options={"crf": "12", "x264-params": "interlaced=1"})
    return np.array(truth)


def _centroids(frames):
    return np.array([segment(f.image, ORANGE, "colour").xy_px[0] for f in frames])


def test_interlaced_markers_are_found_where_they_were(tmp_path):
    path = tmp_path / "50i.mp4"
    truth = _interlaced_clip(path)
    src, frames = _read(path, deinterlace="off")
    assert src.interlaced and src.deinterlace_filter is None
    combed = np.linalg.norm(_centroids(frames) - truth[0::2], axis=1)
    src, frames = _read(path)                                    # auto: the stream says interlaced
    assert src.deinterlace_filter == "bwdif" and len(frames) == 24
    bwdif = np.linalg.norm(_centroids(frames) - truth[0::2], axis=1)
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(24) / 25, atol=1e-9)
    _, frames = _read(path, deinterlace="yadif")
    yadif = np.linalg.norm(_centroids(frames) - truth[0::2], axis=1)
    # Combed, the disc is the blend of two fields half a field's motion apart.
    assert np.median(combed) > 2.0
    assert np.median(bwdif) < 1.0 and np.median(yadif) < 1.0
    # Field rate: one frame per field, each with its own time and position.
    src, frames = _read(path, field_rate=True)
    assert src.deinterlace_filter == "bwdif-fields" and src.fps_nominal == 50 and len(frames) == 48
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(48) / 50, atol=1e-9)
    fields = np.linalg.norm(_centroids(frames) - truth, axis=1)
    assert np.median(fields[2:-2]) < 1.0


def test_progressive_video_is_not_deinterlaced(tmp_path):
    path = _encode(tmp_path / "p.mp4", (code_image(k) for k in range(10)), 25)
    src, frames = _read(path)
    assert not src.interlaced and src.deinterlace_filter is None
    assert [read_code(f.image) for f in frames] == list(range(10))


def test_interlaced_field_rate_through_track_and_export(tmp_path):
    path = tmp_path / "50i.mp4"
    _interlaced_clip(path, n=30)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(take_path), "--field-rate"]) == 0
    take = load_take(take_path)
    assert take.frame_count == 60 and take.source.deinterlace == "bwdif-fields" and take.source.interlaced
    assert take.source.timing.clean
    times, _ = _usd_key_times(take_path, tmp_path / "anim.usda", fps="50")
    np.testing.assert_array_equal(times, np.arange(1, 61))


# --------------------------------------------------------------------------------------------------
# Damage, and timestamps out of order.

def _moving_disc(k: int) -> np.ndarray:
    rng = np.random.default_rng(k)
    image = rng.integers(30, 90, (240, 320, 3), dtype=np.uint8)
    cv2.circle(image, (40 + 3 * k, 120), 20, (0, 140, 255), -1)
    return image


def test_damaged_file_is_reported_and_marked(tmp_path, capsys):
    clean = _encode(tmp_path / "clean.mp4", (_moving_disc(k) for k in range(75)), 25, options={"g": "25"})
    take_path = tmp_path / "clean.json"
    assert main(["track", str(clean), "-o", str(take_path)]) == 0
    assert "damage" not in capsys.readouterr().err
    assert load_take(take_path).source.damaged == () and load_take(take_path).source.decode_errors == 0

    data = bytearray(clean.read_bytes())
    rng = np.random.default_rng(5)
    for i in rng.integers(len(data) // 3, len(data) // 2, 2000):
        data[i] ^= 0xFF
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(bytes(data))
    take_path = tmp_path / "broken.json"
    assert main(["track", str(broken), "-o", str(take_path)]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "damage" in line]
    assert len(err) == 1 and err[0].startswith("mocap2anim: warning:")
    take = load_take(take_path)
    assert len(take.source.damaged) + take.source.decode_errors > 0
    # The damage lies in the middle third of the file: the first second is clean.
    assert all(take.time_s[i] > 0.9 for i in take.source.damaged)
    assert main(["info", str(take_path)]) == 0
    assert "damage " in capsys.readouterr().out


def test_take_with_backwards_timestamps_warns_on_export(tmp_path, capsys):
    path = _encode(tmp_path / "c.mp4", (code_image(k) for k in range(40)), 25)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(take_path)]) == 0
    doc = json.loads(take_path.read_text())
    t = doc["frames"]["time_s"]
    t[10], t[11] = t[11], t[10]          # an edited take: two frames swapped, one time repeated
    t[30] = t[29]
    save_take(take_from_dict(doc), tmp_path / "edited.json")
    capsys.readouterr()
    assert main(["export", str(tmp_path / "edited.json"), "-o", str(tmp_path / "a.usda")]) == 0
    # (The clip is silent: the export also says so, as a note.)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip() and "note:" not in line]
    assert len(err) == 1 and "warning" in err[0]
    assert ("1 timestamp(s) go backwards (frames 11)" in err[0]
            and "duplicated timestamp(s) (frames 30)" in err[0])
    # A clean take exports without a warning (a silent source gets its one note).
    assert main(["export", str(take_path), "-o", str(tmp_path / "b.usda")]) == 0
    note = "mocap2anim: note: c.mp4 has no audio: the export has no sound"
    assert capsys.readouterr().err.strip().splitlines() == [note]


def test_source_info_round_trips(tmp_path):
    scenes = [_upright_scene(k)[0] for k in range(5)]
    path = _encode(tmp_path / "phone.mov", [cv2.rotate(img, _STORE[270]) for img in scenes], 30, rotation=270)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(take_path), "--no-autorotate"]) == 0
    take = load_take(take_path)
    assert take.source.rotation_deg == 0 and take.source.display_rotation_deg == 270
    assert (take.source.width_px, take.source.height_px) == (96, 64)
    again = take_from_dict(take_to_dict(take))
    assert again.source == take.source


def test_portrait_phone_take_tracks_pupils_upright(tmp_path):
    """A real portrait filmed by a phone held upright: stored sideways with a display matrix, the
    pupils come out at the upright picture's hand-marked coordinates."""
    from synth_eyes import real_faces

    faces = real_faces()
    if not faces:
        pytest.skip("no portrait package installed (scikit-image, matplotlib)")
    image, left, right = faces[0]
    h, w = image.shape[:2]
    crop = image[:, (w - 3 * h // 4) // 2:(w + 3 * h // 4) // 2]                    # portrait 3:4
    x0 = (w - 3 * h // 4) // 2
    upright = cv2.resize(crop, (240, 320), interpolation=cv2.INTER_AREA)
    scale = np.array([240 / crop.shape[1], 320 / crop.shape[0]])
    left_px, right_px = (left - [x0, 0]) * scale, (right - [x0, 0]) * scale
    stored = (cv2.rotate(upright, _STORE[270]))  # the phone's landscape sensor
    path = _encode(tmp_path / "portrait.mp4", [stored] * 8, 30, options={"crf": "14"}, rotation=270)
    take_path = tmp_path / "take.json"
    assert main(["track", str(path), "--pupils", "-o", str(take_path)]) == 0
    take = load_take(take_path)
    assert (take.source.width_px, take.source.height_px) == (240, 320)
    d = np.linalg.norm(left_px - right_px)
    e = np.maximum(np.linalg.norm(take.pupils.left_px - left_px, axis=1),
                   np.linalg.norm(take.pupils.right_px - right_px, axis=1)) / d
    assert np.all(e <= 0.05), e
    # Without the rotation the face lies on its side: the tracker finds no upright pupils.
    assert main(["track", str(path), "--pupils", "--no-autorotate", "-o", str(tmp_path / "side.json")]) == 0
    side = load_take(tmp_path / "side.json")
    assert not np.isfinite(side.pupils.left_px).all(axis=1).any() or not (
        np.linalg.norm(side.pupils.left_px - left_px, axis=1) < 0.05 * d).any()


# --------------------------------------------------------------------------------------------------
# A chunk of a long take opens at the key frame before it (skip_to), with the indices, times and
# pictures of a run from the start.

def _vfr_times(n: int, rng) -> np.ndarray:
    return np.cumsum(np.r_[0.0, rng.choice([1 / 60, 1 / 50, 1 / 40], n - 1)]) + 0.5


@pytest.mark.parametrize("suffix,setup", [
    (".mp4", {"max_b_frames": 3, "options": {"g": "24"}}),
    (".mkv", {"max_b_frames": 2, "options": {"g": "30"}}),
    (".mov", {"max_b_frames": 2, "options": {"g": "20", "x264-params": "open-gop=1"}}),
])
def test_skip_to_seeks_and_keeps_indices_times_and_pictures(tmp_path, suffix, setup):
    n = 160
    times = _vfr_times(n, np.random.default_rng(3))
    path = _encode(tmp_path / f"long{suffix}", (code_image(k) for k in range(n)), 60, times=times, **setup)
    _, whole = _read(path)
    assert [read_code(f.image) for f in whole] == list(range(n))
    with open_frames(path) as src:                        # counted from the packets (a batch's chunks)
        assert src._packets() is not None and src.count_frames() == n
    for start in (1, 19, 20, 21, 24, 25, 97, n - 1):
        with open_frames(path) as src:
            assert src.skip_to(start)                     # seeks: does not decode the frames before
            part = list(src)
        assert [f.index for f in part] == list(range(start, n)), (suffix, start)
        assert [f.time_s for f in part] == [f.time_s for f in whole[start:]]
        assert all(np.array_equal(a.image, b.image) for a, b in zip(part, whole[start:])), (suffix, start)


def test_skip_to_decodes_from_the_start_where_times_are_decode_times(tmp_path):
    n = 60
    path = _encode(tmp_path / "b.avi", (code_image(k) for k in range(n)), 25, codec="mpeg4", max_b_frames=2)
    _, whole = _read(path)
    with open_frames(path) as src:                        # counted by decoding: no packet is a picture's
        assert src._packets() is None and src.count_frames() == n
    with open_frames(path) as src:
        assert not src.skip_to(33)                        # AVI: the pictures' times come from reordering
        part = list(src)
    assert [read_code(f.image) for f in part] == list(range(33, n))
    assert [(f.index, f.time_s) for f in part] == [(f.index, f.time_s) for f in whole[33:]]


def test_a_chunk_tracks_what_the_whole_take_tracks(tmp_path):
    from pathlib import Path

    from dataclasses import asdict

    from synth_face_markers import render_face_markers

    from mocap2anim.markers.face_tracker import FaceMarkerTracker
    from mocap2anim.markers.layout import load_layout
    from mocap2anim.track import TrackOptions, track

    layout_path = Path(__file__).resolve().parents[1] / "examples" / "layouts" / "seed_11_markers.json"
    n = 150
    clip = render_face_markers(load_layout(layout_path), "uv", n, static=True, seed=5)
    start = 70
    times = _vfr_times(n, np.random.default_rng(4))
    path = _encode(tmp_path / "face.mp4", clip.frames, 60, times=times, max_b_frames=3,
                   options={"g": "30", "crf": "12"})
    # The colours calibrated on the take's first frames, as a batch gives them to every chunk.
    tracker = FaceMarkerTracker(load_layout(layout_path), "colour")
    tracker.warm_up([f.image for f in _read(path)[1][:tracker.warmup_frames]])
    doc = json.loads(layout_path.read_text())
    doc["ranges"] = {name: asdict(c.range) for name, c in tracker.classes.items()}
    (tmp_path / "layout.json").write_text(json.dumps(doc))
    options = TrackOptions(face_markers=str(tmp_path / "layout.json"))
    whole = track(path, options, progress=False)
    part = track(path, options, progress=False, frames=(start, n))
    assert part.frame_count == n - start
    np.testing.assert_array_equal(part.time_s, whole.time_s[start:])
    # The chunk's trackers start afresh (a batch gives them an overlap to settle): the same markers
    # on the same pictures once they have.
    d = np.linalg.norm(part.markers.xy_px[10:] - whole.markers.xy_px[start + 10:], axis=2)
    assert np.nanmax(d) < 0.5
