"""The take's sound and reference video in the .blend and the USD, on the keys' clock (#19).

Clips from ``synth_av``: a variable-rate video whose frame ``FLASH`` shows a bright square, and an audio
track that clicks at exactly that frame's time, starting 0.3 s before the video (or 0.2 s after it).
After tracking and exporting, the click must sound on the key of the flash frame, read back with bpy
and with pxr, and the reference movie must show the flash on that key.
"""

from __future__ import annotations

import wave
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from mocap2anim.cli import main
from mocap2anim.frames import open_frames
from mocap2anim.take import load_take
from synth_av import vfr_times, write_av_clip

RIGS = Path(__file__).resolve().parents[1] / "rigs"
FLASH = 31


def _clip(tmp_path, audio_lead_s: float, codec: str = "aac", suffix: str = ".mp4", seed: int = 3):
    """Write the clip and track it (no trackers: the timing alone); returns (take path, flash time)."""
    times = vfr_times(60, seed)
    video = write_av_clip(tmp_path / f"clip{suffix}", times, FLASH, float(times[0]) - audio_lead_s, codec)
    take = tmp_path / "take.json"
    assert main(["track", str(video), "-o", str(take)]) == 0
    return take, float(times[FLASH]), times


def _click_time(wav: Path) -> float:
    """Seconds from the WAV's first sample to the click's first loud sample."""
    with wave.open(str(wav)) as w:
        rate = w.getframerate()
        x = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels())[:, 0]
    return int(np.argmax(np.abs(x) > 16000)) / rate


def _key_of(t: float, times_s: np.ndarray, fps: Fraction) -> float:
    """The output frame (1-based, fractional) at source time t."""
    return 1 + (t - float(times_s[0])) * float(fps)


def test_info_shows_the_audio_stream_and_its_offset(tmp_path, capsys):
    take, _, times = _clip(tmp_path, 0.3)
    capsys.readouterr()
    assert main(["info", str(take)]) == 0
    line = [s for s in capsys.readouterr().out.splitlines() if s.startswith("audio")][0]
    assert "aac, 48000 Hz, 1 channel(s)" in line and "0.300 s before the first frame" in line, line
    a = load_take(take).source.audio
    assert abs((a.start_s - times[0]) + 0.3) < 1e-3


@pytest.mark.parametrize("lead", [0.3, -0.2])
def test_blend_sound_and_reference_fall_on_the_flash_key(tmp_path, capsys, lead):
    bpy = pytest.importorskip("bpy")

    take, t_flash, times = _clip(tmp_path, lead)
    out = tmp_path / "anim.blend"
    assert main(["export", str(take), "-o", str(out), "--rig", str(RIGS / "head_rig.blend")]) == 0
    assert "sound anim.wav" in capsys.readouterr().out
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    strips = {s.type: s for s in scene.sequence_editor.strips}
    sound, movie = strips["SOUND"], strips["MOVIE"]
    wav = Path(bpy.path.abspath(sound.sound.filepath))
    assert sound.sound.filepath == "//anim.wav" and wav == tmp_path / "anim.wav"      # relative, beside
    fps = Fraction(scene.render.fps, 1) / Fraction(scene.render.fps_base).limit_denominator(1001)
    grid_times = load_take(take).time_s                                             # the source clock
    click_frame = sound.frame_start + _click_time(wav) * float(fps)
    flash_key = _key_of(t_flash, grid_times, fps)
    # The click sounds where the flash frame's time falls on the keys: within 1.5 ms (measured 0.004 ms
    # with the audio leading, 0.67 ms when AAC starts late: the codec's own alignment; an AAC frame is 21 ms).
    assert abs(click_frame - flash_key) / float(fps) < 1.5e-3, (click_frame, flash_key)
    assert (lead > 0) == (sound.frame_start < 1)          # audio before the video starts before frame 1
    # The reference movie: one picture per key, the source picture on screen at the key's time.
    ref = Path(bpy.path.abspath(movie.filepath))
    assert movie.frame_start == 1 and ref == tmp_path / "anim.reference.mp4"
    with open_frames(ref) as frames:
        bright = [float(f.image.mean()) > 80 for f in frames]
    shown = [k for k in range(len(bright)) if t_flash <= float(times[0]) + k
             / float(fps) < float(times[FLASH + 1])]
    assert [k for k, b in enumerate(bright) if b] == shown and shown, (shown, np.flatnonzero(bright))
    cam = scene.camera
    assert cam.data.show_background_images
    bg = cam.data.background_images[0]
    assert (bg.source == "MOVIE_CLIP" and bg.clip.filepath == "//anim.reference.mp4"
            and bg.clip.frame_start == 1)


def test_usd_sound_falls_on_the_flash_key_and_validates(tmp_path, capsys):
    from pxr import Usd, UsdMedia

    from mocap2anim.export.usd import validate_stage

    take, t_flash, _ = _clip(tmp_path, 0.3, codec="pcm_s16le", suffix=".mov", seed=5)
    out = tmp_path / "anim.usda"
    assert main(["export", str(take), "-o", str(out), "--fps", "30000/1001",
                 "--rig", str(RIGS / "head_rig.usda")]) == 0
    stage = Usd.Stage.Open(str(out))
    audio = UsdMedia.SpatialAudio(stage.GetPrimAtPath("/Face/Sound"))
    assert audio and audio.GetAuralModeAttr().Get() == "nonSpatial"
    wav = Path(audio.GetFilePathAttr().Get().resolvedPath)
    assert wav == tmp_path / "anim.wav"
    tcps = stage.GetTimeCodesPerSecond()
    click = audio.GetStartTimeAttr().Get().GetValue() + _click_time(wav) * tcps
    flash_key = _key_of(t_flash, load_take(take).time_s, Fraction(30000, 1001))
    assert abs(click - flash_key) / tcps < 1.5e-3, (click, flash_key)
    assert validate_stage(out) == []


def test_a_source_without_audio_says_so_once_and_exports(tmp_path, capsys):
    from mocap2anim.frames import write_video

    video = write_video(tmp_path / "mute.mp4", [np.full((64, 64, 3), 90, np.uint8)] * 20, fps=25)
    take = tmp_path / "take.json"
    assert main(["track", str(video), "-o", str(take)]) == 0
    capsys.readouterr()
    assert main(["export", str(take), "-o", str(tmp_path / "a.usda")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "note: mute.mp4 has no audio" in err[0], err
    assert not (tmp_path / "a.wav").exists()
    text = (tmp_path / "a.usda").read_text()
    assert "SpatialAudio" not in text


def test_no_sound_no_reference_and_a_missing_source(tmp_path, capsys):
    pytest.importorskip("bpy")
    take, _, _ = _clip(tmp_path, 0.3)
    out = tmp_path / "anim.blend"
    assert main(["export", str(take), "-o", str(out), "--rig", str(RIGS / "head_rig.blend"),
                 "--no-sound", "--no-reference"]) == 0
    assert not (tmp_path / "anim.wav").exists() and not (tmp_path / "anim.reference.mp4").exists()
    (tmp_path / "clip.mp4").rename(tmp_path / "elsewhere.mp4")
    capsys.readouterr()
    assert main(["export", str(take), "-o", str(tmp_path / "b.usda")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0], err
    # An existing sound file is not overwritten without --force.
    (tmp_path / "elsewhere.mp4").rename(tmp_path / "clip.mp4")
    (tmp_path / "c.wav").write_bytes(b"keep")
    assert main(["export", str(take), "-o", str(tmp_path / "c.usda")]) != 0
    assert (tmp_path / "c.wav").read_bytes() == b"keep" and not (tmp_path / "c.usda").exists()
    # Nor is anything written beside a .blend when one of its side files is in the way.
    (tmp_path / "d.reference.mp4").write_bytes(b"keep")
    assert main(["export", str(take), "-o", str(tmp_path
                                                / "d.blend"), "--rig", str(RIGS / "head_rig.blend")]) != 0
    assert not (tmp_path / "d.wav").exists() and not (tmp_path / "d.blend").exists()


def _mixdown_click_frame(scene, path: Path) -> float:
    """Blender's own mix of the scene's sound: the scene frame where the click is heard."""
    bpy = pytest.importorskip("bpy")

    scene.frame_start = 0                                 # the earliest Blender mixes from
    first = scene.frame_start
    bpy.ops.sound.mixdown(filepath=str(path), container="WAV", codec="PCM", format="S16", mixrate=48000)
    fps = scene.render.fps / scene.render.fps_base
    return first + _click_time(path) * fps


def test_blender_mixes_the_click_onto_the_flash_key(tmp_path):
    """What an animator hears when the .blend plays: Blender's mixdown of the exported scene."""
    bpy = pytest.importorskip("bpy")

    take, t_flash, _ = _clip(tmp_path, 0.3)
    out = tmp_path / "anim.blend"
    assert main(["export", str(take), "-o", str(out), "--rig", str(RIGS / "head_rig.blend"),
                 "--no-reference"]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out))
    heard = _mixdown_click_frame(bpy.context.scene, tmp_path / "mix.wav")
    assert abs(heard - _key_of(t_flash, load_take(take).time_s, Fraction(24))) / 24 < 1.5e-3
