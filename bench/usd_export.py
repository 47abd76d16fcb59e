"""USD export speed: 10,000 frames x 80 shape-key channels, ours against Blender's own exporter, in one run.

    python bench/usd_export.py [--frames 10000] [--channels 80]

Ours: the whole export from a take (resample, FAPs, retarget with an 80-entry mapping, write .usdc).
Blender's: the same weights keyed on a mesh with 80 shape keys, then ``bpy.ops.wm.usd_export``
(timed alone, keying excluded). Needs the ``bpy`` module for the comparison.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synth_face import POINTS, express, neutral_face, true_fapus  # noqa: E402

from mocap2anim.animation import animation_from_take  # noqa: E402
from mocap2anim.export.usd import write_usd  # noqa: E402
from mocap2anim.retarget import load_mapping  # noqa: E402
from mocap2anim.take import MarkerTracks, SourceInfo, Take  # noqa: E402


def make_take(frames: int) -> Take:
    rng = np.random.default_rng(0)
    neutral = neutral_face()
    fapus = true_fapus()
    base = np.array([neutral[p] for p in POINTS])
    t = np.arange(frames) / 24.0
    xy = base[None] + rng.normal(0, 1.0, (frames, len(POINTS), 2)) * np.sin(t)[:, None, None]
    xy[: 12] = base          # a neutral start
    _ = express, fapus
    return Take(SourceInfo("bench", "video", 640, 480, frames, Fraction(24)), t,
                markers=MarkerTracks(POINTS, xy, np.ones((frames, len(POINTS)), bool)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--channels", type=int, default=80)
    args = parser.parse_args()
    take = make_take(args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        probe = animation_from_take(take, 24, "fap")
        sources = [n for n in probe.faps.names]
        entries = [{"source": sources[k % len(sources)], "target": f"key_{k:02d}", "gain": 0.002,
                    "clamp": [-1, 1]}
                   for k in range(args.channels)]
        (tmp / "map.json").write_text(json.dumps({"map": entries}))
        mapping = load_mapping(tmp / "map.json")
        start = time.perf_counter()
        anim = animation_from_take(take, 24, mapping)
        mid = time.perf_counter()
        write_usd(anim, tmp / "ours.usdc", force=True)
        ours = time.perf_counter() - start
        print(f"animation: {anim.frame_count} frames x {len(anim.shape_keys)} shape-key channels")
        print(f"mocap2anim export (resample + FAPs + retarget + write .usdc): {ours:.3f} s "
              f"(of which writing {time.perf_counter() - mid:.3f} s)")
        try:
            import bpy
        except ImportError:
            print("Blender's exporter: bpy is not installed (pip install 'mocap2anim[blender]')")
            return
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.mesh.primitive_plane_add()
        ob = bpy.context.object
        ob.shape_key_add(name="Basis")
        from mocap2anim.blender.keying import key_animation
        for name in anim.shape_keys:
            kb = ob.shape_key_add(name=name)
            kb.slider_min = -1.0
        key_animation(anim, ob, None)
        start = time.perf_counter()
        bpy.ops.wm.usd_export(filepath=str(tmp / "blender.usdc"), export_animation=True,
                              selected_objects_only=False)
        blender = time.perf_counter() - start
        print(f"Blender usd_export of the same animation: {blender:.3f} s")
        print(f"ratio Blender / mocap2anim: {blender / ours:.1f}x (aim: whole export < 0.3 s and >= 10x)")


if __name__ == "__main__":
    main()
