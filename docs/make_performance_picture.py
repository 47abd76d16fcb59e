"""Draw ``docs/images/performance.jpg``, the README's first picture: what the tool is for.

    python docs/make_performance_picture.py      # needs bpy (pip install -e '.[blender]')

Runs the demo (``mocap2anim demo``) into a temporary folder, then for a few moments of the take shows,
side by side: the filmed face (the shipped example), what was tracked on it (the demo's overlay) and
the sample rig keyed from it (``demo.blend`` rendered with Blender's Workbench at the same time).
Also writes the README's ``demo_overlay.png`` (one overlay frame) and ``demo_curves.png`` (the demo's
curve plot) from the same run.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.demo import run_demo
from mocap2anim.frames import open_frames

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images" / "performance.jpg"
#: Source frames to show (30 fps) and what happens in each.
MOMENTS = [(5, "neutral"), (33, "jaw open, eyes right"), (60, "smile, eyes down-left"),
           (80, "brow up, eyes left")]
CROP = (150, 40, 340, 400)          # x, y, w, h of the 640x480 frames around the face
TILE_H = 300


def _frames(path: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    out = {}
    with open_frames(path) as src:
        for k, frame in enumerate(src):
            if k in wanted:
                out[k] = frame.image
            if len(out) == len(wanted):
                break
    return out


def _crop(img: np.ndarray) -> np.ndarray:
    x, y, w, h = CROP
    tile = img[y:y + h, x:x + w]
    return cv2.resize(tile, (int(round(w * TILE_H / h)), TILE_H), interpolation=cv2.INTER_AREA)


def _rig_renders(blend: Path, frames: list[int], fps_in: float, fps_out: float,
                 folder: Path) -> list[np.ndarray]:
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x, scene.render.resolution_y = 260, 300
    scene.render.film_transparent = False
    cam = bpy.data.objects.new("PictureCamera", bpy.data.cameras.new("PictureCamera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = (0.0, -0.55, 1.6)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    cam.data.lens = 80
    out = []
    for k in frames:
        scene.frame_set(1 + int(round(k / fps_in * fps_out)))
        scene.render.filepath = str(folder / f"rig_{k}.png")
        bpy.ops.render.render(write_still=True)
        out.append(cv2.resize(cv2.imread(scene.render.filepath), (260, TILE_H)))
    return out


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        result = run_demo(tmp / "demo", progress=False)
        ks = [k for k, _ in MOMENTS]
        source = _frames(ROOT / "examples" / "demo" / "demo.mp4", set(ks))
        overlay = _frames(result.folder / "overlay.mp4", set(ks))
        rigs = _rig_renders(result.folder / "demo.blend", ks, 30.0, 24.0, tmp)
        # The README's overlay and curves pictures, from the same run.
        cv2.imwrite(str(OUT.with_name("demo_overlay.png")), overlay[60])
        cv2.imwrite(str(OUT.with_name("demo_curves.png")), cv2.imread(str(result.folder / "curves.png")))
    rows = []
    for (k, what), rig in zip(MOMENTS, rigs):
        row = np.hstack([_crop(source[k]), _crop(overlay[k]), rig])
        cv2.putText(row, f"{k / 30:.2f} s: {what}", (8, TILE_H - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(row)
    header = np.full((28, rows[0].shape[1], 3), 255, np.uint8)
    w = _crop(source[ks[0]]).shape[1]
    for x, label in ((8, "filmed (rendered performer)"), (w + 8, "tracked"),
                     (2 * w + 8, "the sample rig, keyed")):
        cv2.putText(header, label, (x, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (40, 40, 40), 1, cv2.LINE_AA)
    # Two moments per line keeps the picture wide rather than tall.
    half = (len(rows) + 1) // 2
    left = np.vstack([header] + rows[:half])
    right = np.vstack([header] + rows[half:])
    picture = np.hstack([left, np.full((left.shape[0], 6, 3), 255, np.uint8), right])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT), picture, [cv2.IMWRITE_JPEG_QUALITY, 88])
    print(f"wrote {OUT} ({picture.shape[1]}x{picture.shape[0]})")


if __name__ == "__main__":
    main()
