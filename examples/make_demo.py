"""Make the demo take in ``examples/demo/``: a performer rendered in 3D with Blender, with its ground truth.

    python examples/make_demo.py [--force] [--sound-only] [--markerless]

The performer is ``tests/render3d.py``'s: a head wearing a real portrait (scikit-image's astronaut),
eyeballs that turn in their sockets and lids that blink, a face that opens its jaw, smiles and raises
its brows, 11 coloured markers on the skin at their MPEG-4 feature points, a 30 mm AprilTag on a head
band and a real photograph behind; the head turns +-16 deg, the eyes +-22 deg. Written: ``demo.mp4``
(4 s, 30 fps, H.264), ``camera.json``, ``layout.json``, ``truth.json`` (head pose, markers, pupils,
gaze, blinks, FAPs: what the renderer was told to do) and ``demo.json``. The video carries a sound
track: a short tone as each blink begins (the truth's own onsets), so sync can be heard. Needs ``bpy``
(``pip install -e '.[blender]'``); about a minute. ``--sound-only`` puts the sound track on the existing
``demo.mp4`` (its pictures copied as they are). ``--markerless`` makes ``examples/markerless/`` instead:
the same performer without markers or tag (3 s, ``mocap2anim demo --markerless``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import render3d  # noqa: E402
from synth_av import add_audio, tone_bursts  # noqa: E402

OUT = ROOT / "examples" / "demo"
FRAMES = 120
MARKERLESS = ROOT / "examples" / "markerless"
MARKERLESS_FRAMES = 90


def _rounded(value, digits: int = 5):
    """The truth with floats rounded (a smaller file; far below every tolerance)."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, list):
        return [_rounded(v, digits) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    return value


def add_soundtrack(video: Path, truth: dict) -> None:
    """Replace ``video`` by itself with a tone at each blink onset of ``truth`` (audio from time 0)."""
    import numpy as np

    t, shut = np.array(truth["time_s"]), np.array(truth["blink"], bool)
    onsets = t[np.flatnonzero(shut[1:] & ~shut[:-1]) + 1]
    samples = tone_bursts(float(t[-1]) + 0.5, onsets)
    with tempfile.TemporaryDirectory() as tmp:
        add_audio(video, Path(tmp) / "with_sound.mp4", samples, start_s=0.0)
        shutil.copyfile(Path(tmp) / "with_sound.mp4", video)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="replace an existing example")
    parser.add_argument("--sound-only", action="store_true", help="only put the sound track on demo.mp4")
    parser.add_argument("--markerless", action="store_true",
                        help="make examples/markerless/ (no markers, no tag) instead")
    args = parser.parse_args()
    if args.markerless:
        make_markerless(args.force)
        return
    if args.sound_only:
        add_soundtrack(OUT / "demo.mp4", json.loads((OUT / "truth.json").read_text()))
        print(f"wrote {OUT / 'demo.mp4'} with its sound track")
        return
    if (OUT / "demo.mp4").exists() and not args.force:
        sys.exit(f"error: {OUT / 'demo.mp4'} exists (use --force to replace it)")
    perf = render3d.performance(FRAMES, blinks_s=(1.25, 2.35, 3.45))
    with tempfile.TemporaryDirectory() as tmp:
        clip = render3d.render_clip(tmp, perf, progress=True)
        print()
        OUT.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(clip.video, OUT / "demo.mp4")
    add_soundtrack(OUT / "demo.mp4", clip.truth)
    (OUT / "truth.json").write_text(json.dumps(_rounded(clip.truth)))
    render3d.write_layout(OUT / "layout.json", "demo: 11 coloured markers on a rendered performer, static "
                                               "camera")
    render3d.write_camera(OUT / "camera.json")
    (OUT / "demo.json").write_text(json.dumps({"video": "demo.mp4", "camera": "camera.json",
                                               "layout": "layout.json",
                                               "truth": "truth.json", "head": "fiducial",
                                               "fiducial_dict": clip.truth["tag_dict"],
                                               "marker_size_m": clip.truth["tag_m"], "pupils": True},
                                              indent=1))
    print(f"wrote {OUT}: demo.mp4 ({FRAMES} frames), camera.json, layout.json, truth.json, demo.json")


def make_markerless(force: bool) -> None:
    """The markerless example: the performer without markers or tag, with its truth."""
    if (MARKERLESS / "clip.mp4").exists() and not force:
        sys.exit(f"error: {MARKERLESS / 'clip.mp4'} exists (use --force to replace it)")
    perf = render3d.performance(MARKERLESS_FRAMES)
    with tempfile.TemporaryDirectory() as tmp:
        clip = render3d.render_clip(tmp, perf, markers=False, tag=False, progress=True)
        print()
        MARKERLESS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(clip.video, MARKERLESS / "clip.mp4")
    (MARKERLESS / "truth.json").write_text(json.dumps(_rounded(clip.truth)))
    render3d.write_camera(MARKERLESS / "camera.json")
    (MARKERLESS / "demo.json").write_text(json.dumps({"video": "clip.mp4", "camera": "camera.json",
                                                      "truth": "truth.json", "landmarks": True}, indent=1))
    print(f"wrote {MARKERLESS}: clip.mp4 ({MARKERLESS_FRAMES} frames), camera.json, truth.json, demo.json")


if __name__ == "__main__":
    main()
