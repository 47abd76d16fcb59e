"""The command line: real runs, one clear line for bad input, never a half-written output."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import index_image, irregular_times_ms
from mocap2anim.cli import main
from mocap2anim.frames import write_video
from mocap2anim.take import load_take


@pytest.fixture
def video(tmp_path, rng):
    times = irregular_times_ms(rng, 40, start_ms=200)
    path = write_video(tmp_path / "clip.mp4", (index_image(i) for i in range(40)), times)
    return path, times


def test_track_writes_a_take_with_every_frame(tmp_path, video, capsys):
    path, times = video
    out = tmp_path / "take.json"
    assert main(["track", str(path), "-o", str(out)]) == 0
    take = load_take(out)
    np.testing.assert_array_equal(take.time_s, times)
    assert take.source.frame_count == 40 and take.source.kind == "video" and take.source.codec == "h264"
    assert take.source.timing.vfr
    assert "40 frames" in capsys.readouterr().out
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "40 decoded" in text and "variable frame rate" in text


def test_track_image_folder_with_rational_rate(tmp_path):
    import cv2

    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(5):
        cv2.imwrite(str(folder / f"{i:03d}.png"), index_image(i))
    out = tmp_path / "take.json"
    assert main(["track", str(folder), "--images-fps", "30000/1001", "-o", str(out)]) == 0
    take = load_take(out)
    np.testing.assert_allclose(take.time_s, np.arange(5) * 1001 / 30000, rtol=0, atol=1e-15)
    assert take.source.kind == "images" and take.source.timing.clean


def _good_take_doc(tmp_path, video) -> dict:
    out = tmp_path / "good.json"
    assert main(["track", str(video[0]), "-o", str(out)]) == 0
    return json.loads(out.read_text())


def _bad_input(case: str, tmp_path: Path, video) -> tuple[list[str], Path]:
    """The ten kinds of bad input: (argv, output path that must not appear or change)."""
    out = tmp_path / "out" / "result.json"
    out.parent.mkdir()
    usd = tmp_path / "out" / "anim.usda"
    if case == "not_a_video":
        bad = tmp_path / "notes.mp4"
        bad.write_text("hello\n" * 100)
        return ["track", str(bad), "-o", str(out)], out
    if case == "empty_file":
        bad = tmp_path / "empty.mov"
        bad.write_bytes(b"")
        return ["track", str(bad), "-o", str(out)], out
    if case == "missing_file":
        return ["track", str(tmp_path / "missing.mp4"), "-o", str(out)], out
    if case == "folder_without_images":
        folder = tmp_path / "nothing"
        folder.mkdir()
        (folder / "a.txt").write_text("x")
        return ["track", str(folder), "-o", str(out)], out
    if case == "unwritable_output":
        return (["track", str(video[0]), "-o", "/proc/mocap2anim-test/take.json"],
                Path("/proc/mocap2anim-test/take.json"))
    if case == "existing_output":
        out.write_text("keep me")
        return ["track", str(video[0]), "-o", str(out)], out
    doc = _good_take_doc(tmp_path, video)
    if case == "truncated_json":
        text = json.dumps(doc)
        (tmp_path / "bad.json").write_text(text[: len(text) // 2])
    elif case == "wrong_version":
        doc["version"] = 7
        (tmp_path / "bad.json").write_text(json.dumps(doc))
    elif case == "ragged_arrays":
        doc["frames"]["time_s"] = [[0.0], [0.1, 0.2]]
        (tmp_path / "bad.json").write_text(json.dumps(doc))
    elif case == "nan_not_allowed":
        doc["frames"]["time_s"][5] = None
        (tmp_path / "bad.json").write_text(json.dumps(doc))
    return ["export", str(tmp_path / "bad.json"), "-o", str(usd)], usd


BAD = {
    "not_a_video": "is not a video",
    "empty_file": "empty file",
    "missing_file": "does not exist",
    "folder_without_images": "holds no images",
    "truncated_json": "not valid JSON",
    "wrong_version": "version: is 7, newer than",
    "ragged_arrays": "frames.time_s",
    "nan_not_allowed": "frames.time_s: is NaN/null at [5]",
    "unwritable_output": "/proc/mocap2anim-test",
    "existing_output": "already exists (use --force",
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_gives_one_clear_line_and_no_output(tmp_path, video, capsys, case):
    argv, out = _bad_input(case, tmp_path, video)
    before = out.read_bytes() if out.exists() else None
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("mocap2anim: error: ") and BAD[case] in lines[0], lines[0]
    assert "Traceback" not in err
    if before is None:
        assert not out.exists()
    else:
        assert out.read_bytes() == before
    leftovers = [p.name for p in out.parent.iterdir()] if out.parent.is_dir() else []
    assert not [n for n in leftovers if ".part" in n], leftovers


def test_unwritable_folder_without_root(tmp_path, video):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders; /proc covers the unwritable case")
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    assert main(["track", str(video[0]), "-o", str(folder / "t.json")]) == 2
    assert not list(folder.iterdir())


def test_console_script_and_module_run_without_traceback(tmp_path):
    missing = tmp_path / "missing.mp4"
    for cmd in ([sys.executable, "-m", "mocap2anim"], [str(Path(sys.executable).with_name("mocap2anim"))]):
        if not Path(cmd[-1]).exists() and cmd[-1] != "mocap2anim":
            continue
        r = subprocess.run(cmd + ["track", str(missing), "-o", str(tmp_path / "t.json")],
                           capture_output=True, text=True)
        assert r.returncode == 2
        assert r.stderr.strip() == f"mocap2anim: error: input {str(missing)!r} does not exist"
    r = subprocess.run([sys.executable, "-m", "mocap2anim", "--debug", "track", str(missing), "-o",
                        str(tmp_path / "t.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" in r.stderr
