"""Blender keying speed: the whole import of 10,000 frames x 80 channels against a keyframe_insert loop.

    python bench/blender_keys.py [--frames 10000] [--channels 80] [--loop-frames N]

Ours: load the take file (JSON, and the same take in its binary ``.npz`` form), resample, FAPs, map
(80 entries), key in bulk through the slotted action's channelbag (the add-on's code path). The loop:
``key_block.value = w; key_block.keyframe_insert(...)`` per key on the same weights (``--loop-frames``
times it on fewer frames and scales per key, if the full loop is too slow to wait for; by default the
full loop runs).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import bpy  # noqa: E402

from usd_export import make_take  # noqa: E402

from mocap2anim.animation import animation_from_take  # noqa: E402
from mocap2anim.blender.keying import key_animation  # noqa: E402
from mocap2anim.retarget import load_mapping  # noqa: E402
from mocap2anim.take import load_take, save_take  # noqa: E402


def scene_with_keys(names):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_plane_add()
    ob = bpy.context.object
    ob.shape_key_add(name="Basis")
    for n in names:
        ob.shape_key_add(name=n).slider_min = -1.0
    return ob


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--channels", type=int, default=80)
    parser.add_argument("--loop-frames", type=int, default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        take_path = save_take(make_take(args.frames), tmp / "take.json")
        probe = animation_from_take(load_take(take_path), 24, "fap")
        entries = [{"source": probe.faps.names[k % len(probe.faps.names)], "target": f"key_{k:02d}",
                    "gain": 0.002, "clamp": [-1, 1]} for k in range(args.channels)]
        (tmp / "map.json").write_text(json.dumps({"map": entries}))
        names = [e["target"] for e in entries]
        binary_path = save_take(load_take(take_path), tmp / "take.npz")
        for label, path in (("JSON take", take_path), ("binary take (.npz)", binary_path)):
            ob = scene_with_keys(names)
            start = time.perf_counter()
            take = load_take(path)
            loaded = time.perf_counter()
            anim = animation_from_take(take, 24, load_mapping(tmp / "map.json"))
            made = time.perf_counter()
            report = key_animation(anim, ob, None)
            ours = time.perf_counter() - start
            print(f"whole import, {label} (load {loaded - start:.3f} + resample, FAPs, map "
                  f"{made - loaded:.3f} + bulk keys {ours - (made - start):.3f}): {ours:.3f} s, "
                  f"{report.keys} keys")
        ob = scene_with_keys(names)
        blocks = ob.data.shape_keys.key_blocks
        frames = args.loop_frames or anim.frame_count
        start = time.perf_counter()
        for f in range(frames):
            for c, name in enumerate(anim.shape_keys):
                kb = blocks[name]
                kb.value = float(anim.weights[f, c])
                kb.keyframe_insert("value", frame=f + 1)
        loop = (time.perf_counter() - start) * anim.frame_count / frames
        per_key = loop / (anim.frame_count * len(anim.shape_keys)) * 1e6
        note = "" if frames == anim.frame_count else f" (timed on {frames} frames, scaled)"
        print(f"keyframe_insert loop on the same data: {loop:.2f} s{note}, {per_key:.1f} us a key")
        print(f"ratio loop / ours (binary take): {loop / ours:.0f}x (aim: < 0.5 s and >= 30x; issue #23: "
              f"<= 0.3 s)")


if __name__ == "__main__":
    main()
