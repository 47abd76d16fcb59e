"""A fiducial's head exported through a sway through frontal: renders the test never saw.

    python bench/sway_export.py [--clips N]

``tests/render3d.py``'s sway (a 30 mm tag on the forehead, +-35 deg of yaw through frontal from the
first frame, 25-45 ms between frames, H.264), rendered with other noise and frame times than the test's
own clip (``tests/test_render3d.py``, render seed 5, timing seed 9, listed first), tracked with
``--head fiducial`` and exported at 24 fps. Each key is measured, as an animator measures, from the
first key: its rotation relative to the first key's against the truth's at the key's own time. Printed
per clip, median and worst key (deg), for the keys as exported (the precision-weighted spline of
``mocap2anim/rotation_spline.py``), for the local quadratic fit that keyed them before (the take
without its precisions), and unsmoothed. The aim (#20): median <= 0.3, worst <= 1.5.

Each clip is rendered once (about 2 s a frame; cached in the temp folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mocap2anim.animation import animation_from_take  # noqa: E402
from mocap2anim.landmarks.facemesh import quiet_descriptor  # noqa: E402
from mocap2anim.track import TrackOptions, track  # noqa: E402

#: (render seed, timing seed): the test's clip first, then held-out ones.
SEEDS = ((5, 9), (11, 3), (12, 4), (13, 5), (14, 6), (15, 7), (16, 8))
WIDTHS = (16, 18, 14)


def key_errors(take, render3d, **kw) -> np.ndarray:
    """Degrees per 24 fps key, measured from the first key (as ``tests/test_render3d.py`` does)."""
    anim = animation_from_take(take, 24, "fap", **kw)
    return render3d.sway_key_errors(anim.grid.times_s, anim.head_quat_wxyz)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clips", type=int, default=5, help="how many clips (default 5, at most 7)")
    args = parser.parse_args()
    try:
        import bpy  # noqa: F401
    except ImportError:
        sys.exit("bench/sway_export.py: needs bpy (pip install '.[blender]')")
    import render3d

    cache = Path(tempfile.gettempdir()) / "mocap2anim-bench"
    print(f"{'clip (render, timing seed)':<28}" + "".join(f"{h:>{w}}" for h, w in zip(
        ("exported", "local quadratic", "unsmoothed"), WIDTHS)))
    medians = []
    for render_seed, timing_seed in SEEDS[: args.clips]:
        with quiet_descriptor(1):                 # Blender reports every frame it saves
            clip = render3d.cached_clip(cache, f"sway-{render_seed}-{timing_seed}", make=render3d.sway,
                                        markers=False, seed=render_seed, perf_kwargs={"seed": timing_seed})
        camera = render3d.write_camera(clip.video.parent / "camera.json")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            take = track(str(clip.video), TrackOptions(head="fiducial", camera=str(camera),
                                                       marker_size_m=render3d.TAG_M), progress=False)
        before = dataclasses.replace(take, head=dataclasses.replace(take.head, rotation_precision=None))
        columns = [key_errors(take, render3d), key_errors(before, render3d),
                   key_errors(take, render3d, head_smoothing_s=0.0)]
        medians.append([np.median(e) for e in columns])
        label = f"{render_seed}, {timing_seed}"
        if (render_seed, timing_seed) == SEEDS[0]:
            label += " (the test's)"
        print(f"{label:<28}" + "".join(f"{f'{np.median(e):.2f} / {e.max():.2f}':>{w}}"
                                       for e, w in zip(columns, WIDTHS)))
    m = np.array(medians)
    overall = np.median(m, axis=0)
    print(f"{'median over clips':<28}" + "".join(f"{v:>{w}.2f}" for v, w in zip(overall, WIDTHS)))
    print(f"clips with the exported median <= 0.3 deg: {int((m[:, 0] <= 0.3).sum())} of {len(m)}")


if __name__ == "__main__":
    main()
