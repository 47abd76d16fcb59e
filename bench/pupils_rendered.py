"""Pupils and blinks on the rendered performer (tests/render3d.py, Blender): turned heads and glasses.

    python bench/pupils_rendered.py

Each clip is rendered once (about a second a frame; cached in the temp folder) and tracked with
``--pupils`` alone. Printed per clip: the share of open-eye frames within e <= 0.05 (BioID's measure:
the worse eye's error over the true eye distance), by band of head yaw; open-eye frames reported more
than 0.1 off (wrong) and not reported (lost); blinks found on shut frames (recall) and on open ones.

- turn: the test performance with the head motion x2.6 (yaw +-42, pitch +-21, roll +-16 deg, up to
  5 deg a frame), two blinks with the head turned 15 deg;
- turn 40: ``render3d.turn`` (tests/test_render3d.py's turned-head clip): to 40 deg in 9 frames, a
  blink there, then to 36 deg the other way;
- glasses: the test performance (head +-16 deg) wearing round glasses with two reflections a lens;
  thick glasses: wearing thick rectangular ones (``render3d.THICK_LENS``);
- glasses, turn 25: ``render3d.turn`` to 25 deg, wearing them;
- small face: the test performance's first 2 s, 2.25 m from the camera (25 px between the pupils, the
  face 60 px wide), in front of the photograph, which holds a "face" Haar's cascade finds in the wood;
- blue irises, light-blue irises: the test performance with the iris of another colour (``render3d.IRISES``;
  brown elsewhere): only the pupil is darker than the skin's shadows; blue irises, turn: with the head
  motion x2.6; grey irises, glasses: with the round glasses;
- darker, dark, darkest skin: the test performance with the portrait's colours scaled by 0.85, 0.65 and
  0.45 (warmer as they darken; ``render3d.SKINS``), hair and brows with it;
- stylised rig: the sample rig (``rigs/head_rig.blend``, tests/render_rig.py) as a CG character, its eyes
  looking about, the head turning and rolling, a blink; stylised, glasses: wearing the round glasses.

Then, for the turned-head clips, a take (or a batch chunk) that begins with the head turned: a fresh
tracker started at every third frame whose yaw is 12 deg or more, run for 12 frames. Printed per clip:
the starts, the share of their open-eye frames within e <= 0.05, those more than 0.1 off (wrong) and
not reported (lost), and the starts that took a background "face" (a box under 100 px).
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mocap2anim.landmarks.facemesh import quiet_descriptor  # noqa: E402
from mocap2anim.track import TrackOptions, track  # noqa: E402

CLIPS = {
    "turn": dict(perf_kwargs={"head_deg": 2.6}),
    "turn 40": dict(make="turn"),
    "glasses": dict(glasses=True),
    "thick glasses": dict(glasses="thick"),
    "glasses, turn 25": dict(make="turn", glasses=True, perf_kwargs={"yaw_deg": 25.0}),
    "small face": dict(background_m=3.0, perf_kwargs={"n": 60, "distance_m": 2.25}),
    "blue irises": dict(iris="blue"),
    "light-blue irises": dict(iris="light blue"),
    "blue irises, turn": dict(iris="blue", perf_kwargs={"head_deg": 2.6}),
    "grey irises, glasses": dict(iris="grey", glasses=True),
    "darker skin": dict(skin="darker"),
    "dark skin": dict(skin="dark"),
    "darkest skin": dict(skin="darkest"),
    "stylised rig": dict(rig=True),
    "stylised, glasses": dict(rig=True, glasses=True),
}
BANDS = ((0, 15), (15, 25), (25, 35), (35, 50))


def main() -> None:
    try:
        import bpy  # noqa: F401
    except ImportError:
        sys.exit("bench/pupils_rendered.py: needs bpy (pip install '.[blender]')")
    import render3d
    import render_rig

    print(f"{'clip':<18}" + "".join(f"{f'|yaw| {lo}-{hi}':>13}" for lo, hi in BANDS)
          + f"{'all':>7}{'wrong':>7}{'lost':>6}{'blinks':>9}{'on open':>9}")
    cache = Path(tempfile.gettempdir()) / "mocap2anim-bench"
    started = []
    for name, spec in CLIPS.items():
        with quiet_descriptor(1):                 # Blender reports every frame it saves
            if spec.get("rig"):
                video, truth = render_rig.cached_rig_clip(cache, spec.get("glasses", False))
            else:
                kwargs = dict(spec)
                if kwargs.get("make") == "turn":
                    kwargs["make"] = render3d.turn
                clip = render3d.cached_clip(cache, name.replace(",", "").replace(" ", "-"), markers=False,
                                            tag=False, **kwargs)
                video, truth = clip.video, clip.truth
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            take = track(str(video), TrackOptions(pupils=True), progress=False)
        left, right = np.array(truth["pupils_left_px"]), np.array(truth["pupils_right_px"])
        e = np.maximum(np.linalg.norm(take.pupils.left_px - left, axis=1),
                       np.linalg.norm(take.pupils.right_px - right, axis=1))
        e /= np.linalg.norm(left - right, axis=1)
        open_, shut = np.array(truth["eyes_open"]), np.array(truth["blink"])
        yaw = np.abs(np.array(truth.get("head_rot_deg", truth.get("head_deg")))[:, 0])
        cells = []
        for lo, hi in BANDS:
            m = open_ & (yaw >= lo) & (yaw < hi)
            cells.append(f"{np.mean(e[m] <= 0.05):>12.0%}" if m.any() else f"{'-':>12}")
        blink = take.pupils.blink
        print(f"{name:<18}" + " ".join(cells) + f"{np.mean(e[open_] <= 0.05):>7.0%}"
              f"{np.sum(open_ & (e > 0.1)):>7d}{np.sum(open_ & np.isnan(e)):>6d}"
              f"{f'{np.sum(blink & shut)}/{shut.sum()}':>9}{np.sum(blink & open_):>9d}")
        if name in TURNED_STARTS:
            started.append((name, video, truth))
    print(f"\nstarted on a turned head (|yaw| >= {START_MIN_YAW:.0f} deg, {START_FRAMES} frames from each "
          "start):")
    print(f"{'clip':<18}{'starts':>7}{'e <= 0.05':>11}{'wrong':>7}{'lost':>6}{'background face':>17}")
    for name, video, truth in started:
        print(f"{name:<18}" + _turned_starts(video, truth))


TURNED_STARTS = ("turn", "turn 40", "glasses, turn 25")
START_MIN_YAW, START_FRAMES = 12.0, 12


def _turned_starts(video, truth) -> str:
    """One row of the turned-start table: a fresh PupilTracker from every third frame with the head
    turned by START_MIN_YAW or more, for START_FRAMES frames each."""
    from mocap2anim.eyes.pupils import PupilTracker
    from mocap2anim.frames import open_frames

    with open_frames(video) as src:
        frames = [f.image for f in src]
    left, right = np.array(truth["pupils_left_px"]), np.array(truth["pupils_right_px"])
    open_ = np.array(truth["eyes_open"])
    yaw = np.abs(np.array(truth["head_rot_deg"])[:, 0])
    starts = [i for i in range(0, len(frames) - 6, 3) if yaw[i] >= START_MIN_YAW]
    errors, background = [], 0
    for start in starts:
        tracker = PupilTracker()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for i in range(start, min(start + START_FRAMES, len(frames))):
                r = tracker(frames[i])
                if open_[i]:
                    worse = np.maximum(np.linalg.norm(r.left_px - left[i]),
                                       np.linalg.norm(r.right_px - right[i]))
                    errors.append(worse / np.linalg.norm(left[i] - right[i]))
        background += bool(np.isfinite(r.face).all() and r.face[2] < 100)
    e = np.array(errors)
    return (f"{len(starts):>7d}{np.mean(e <= 0.05):>11.0%}{np.sum(e > 0.1):>7d}{np.sum(np.isnan(e)):>6d}"
            f"{background:>17d}")


if __name__ == "__main__":
    main()
