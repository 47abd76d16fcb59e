"""Frame source: every decoded frame, in order, with its real presentation timestamp."""

from __future__ import annotations

import tracemalloc
from fractions import Fraction

import cv2
import numpy as np
import pytest

from conftest import decoded_index_level, index_image, index_level, irregular_times_ms
from mocap2anim.errors import InputError
from mocap2anim.frames import open_frames, write_video
from mocap2anim.timestamps import analyse_timestamps


def _write(path, times, size=(64, 48), **kw):
    w, h = size
    return write_video(path, (index_image(i, w, h) for i in range(len(times))), times, **kw)


def _read(path, **kw):
    with open_frames(path, **kw) as src:
        frames = list(src)
    return src, frames


@pytest.mark.parametrize("suffix", [".mp4", ".mov", ".mkv"])
def test_variable_rate_video_comes_back_with_every_frame_and_exact_times(tmp_path, rng, suffix):
    times = irregular_times_ms(rng, 90, start_ms=1500)
    path = _write(tmp_path / f"vfr{suffix}", times)
    src, frames = _read(path)
    assert [f.index for f in frames] == list(range(90))
    got = np.array([f.time_s for f in frames])
    np.testing.assert_array_equal(got, times)  # exact, not approximately
    levels = np.array([decoded_index_level(f.image) for f in frames])
    np.testing.assert_allclose(levels, [index_level(i) for i in range(90)], atol=6)
    assert frames[0].image.shape == (48, 64, 3) and frames[0].image.dtype == np.uint8
    assert (src.width_px, src.height_px) == (64, 48)
    assert analyse_timestamps(got, src.fps_nominal).vfr


def test_constant_rate_avi(tmp_path):
    times = np.arange(45) / 25.0
    path = _write(tmp_path / "cfr.avi", times, fps=25)
    src, frames = _read(path)
    assert len(frames) == 45
    np.testing.assert_allclose([f.time_s for f in frames], times, atol=1e-12)
    assert src.fps_nominal == 25
    assert analyse_timestamps(np.array([f.time_s for f in frames]), src.fps_nominal).clean


def test_dropped_and_duplicated_frames_are_kept_and_found(tmp_path):
    times = list(np.arange(60) * 40 / 1000)
    del times[20:24]                      # the camera dropped four frames
    times.insert(40, times[39])           # and stamped one frame twice
    times = np.array(times)
    path = _write(tmp_path / "drops.mkv", times, fps=25)
    src, frames = _read(path)
    got = np.array([f.time_s for f in frames])
    assert len(got) == len(times)
    np.testing.assert_array_equal(got, times)
    findings = analyse_timestamps(got, src.fps_nominal)
    assert [g.index for g in findings.gaps] == [20]
    assert findings.gaps[0].missing_frames == 4
    assert findings.duplicates == (40,)


def test_opencv_loses_the_real_timestamps(tmp_path, rng):
    """Why video goes through PyAV: OpenCV shifts every time to start at 0."""
    times = irregular_times_ms(rng, 40, start_ms=1500)
    path = _write(tmp_path / "offset.mkv", times)
    cap = cv2.VideoCapture(str(path))
    cv_times = []
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        cv_times.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
    cap.release()
    cv_times = np.array(cv_times)
    assert len(cv_times) == 40
    assert abs(cv_times[0] - 0.0) < 1e-9 and abs(cv_times[0] - times[0]) > 1.0   # OpenCV: wrong origin
    np.testing.assert_allclose(np.diff(cv_times), np.diff(times), atol=1e-6)     # same intervals
    _, frames = _read(path)
    np.testing.assert_array_equal([f.time_s for f in frames], times)             # ours: the real PTS


def test_memory_stays_flat_while_streaming(tmp_path):
    n = 1500
    path = _write(tmp_path / "long.mp4", np.arange(n) / 30.0, size=(320, 240), crf=35)
    tracemalloc.start()
    try:
        with open_frames(path) as src:
            for frame in src:
                if frame.index == 100:
                    base = tracemalloc.get_traced_memory()[0]
                last = frame.index
            grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert last == n - 1
    # 1400 more frames of 230 kB each would be 320 MB if any were kept.
    assert grown < 2_000_000, f"memory grew by {grown} bytes while streaming"


def test_image_folder_glob_and_single_image(tmp_path):
    folder = tmp_path / "shots"
    folder.mkdir()
    for i in (1, 2, 10):   # natural order: 1, 2, 10
        cv2.imwrite(str(folder / f"f{i}.png"), index_image(i))
    (folder / "notes.txt").write_text("not an image")
    src, frames = _read(folder, images_fps=Fraction(30000, 1001))
    assert [round(decoded_index_level(f.image)) for f in frames] == [index_level(i) for i in (1, 2, 10)]
    np.testing.assert_array_equal([f.time_s for f in frames],
                                  [0.0, float(Fraction(1001, 30000)), float(Fraction(2002, 30000))])
    assert src.kind == "images" and src.fps_nominal == Fraction(30000, 1001)
    _, frames = _read(str(folder / "f1*.png"))
    assert len(frames) == 2
    _, frames = _read(folder / "f2.png")
    assert len(frames) == 1 and frames[0].time_s == 0.0


@pytest.mark.parametrize("case", ["missing", "empty", "not_video", "empty_folder", "no_match", "bad_image",
                                  "mixed_sizes"])
def test_bad_inputs_raise_input_error(tmp_path, case):
    if case == "missing":
        target = tmp_path / "nope.mp4"
    elif case == "empty":
        target = tmp_path / "empty.mp4"
        target.write_bytes(b"")
    elif case == "not_video":
        target = tmp_path / "notes.mp4"
        target.write_text("this is text, not a video\n" * 50)
    elif case == "empty_folder":
        target = tmp_path / "folder"
        target.mkdir()
        (target / "readme.txt").write_text("x")
    elif case == "no_match":
        target = str(tmp_path / "*.png")
    elif case == "bad_image":
        target = tmp_path / "broken.png"
        target.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)
    else:
        target = tmp_path / "sizes"
        target.mkdir()
        cv2.imwrite(str(target / "a.png"), index_image(0, 64, 48))
        cv2.imwrite(str(target / "b.png"), index_image(1, 32, 48))
    with pytest.raises(InputError) as info:
        _read(target)
    assert str(tmp_path) in str(info.value) or "pattern" in str(info.value)


def test_prefetched_frames_keep_their_order_errors_and_an_early_stop():
    import threading

    from mocap2anim.frames import Frame, prefetched

    def frames(n, fail_at=None):
        for k in range(n):
            if k == fail_at:
                raise InputError(f"frame {k} cannot be decoded")
            yield Frame(index=k, time_s=k / 30, image=np.full((4, 4, 3), k % 256, np.uint8))

    assert [f.index for f in prefetched(frames(500), depth=3)] == list(range(500))
    got = []
    with pytest.raises(InputError, match="frame 37"):
        for f in prefetched(frames(100, fail_at=37)):
            got.append(f.index)
    assert got == list(range(37))                                 # every frame before the error
    it = prefetched(frames(10 ** 6))
    assert next(it).index == 0
    it.close()                                                    # the caller stops early
    assert not any(t.name == "mocap2anim-decode" and t.is_alive() for t in threading.enumerate())
