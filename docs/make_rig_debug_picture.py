"""Draw ``docs/images/rig_debug.jpg`` for the README: two frames of ``track --debug-overlay``.

    python docs/make_rig_debug_picture.py

The head rig rendered in 3D over a photograph with an orange ball and cat fur in the markers' hue
band (``tests/synth_rig_scenes.py``, the "orange_ball" condition): a frame the tracker posed and a
frame it lost, as the debug overlay shows them.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from synth_rig_scenes import render_rig_clip  # noqa: E402

from mocap2anim.camera import save_camera  # noqa: E402
from mocap2anim.overlay import draw_rig_search  # noqa: E402
from mocap2anim.track import TrackOptions, head_rig_search  # noqa: E402

OUT = ROOT / "docs" / "images" / "rig_debug.jpg"


def main() -> None:
    clip = render_rig_clip("orange_ball", n=40, seed=11)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "frames"
        folder.mkdir()
        for k, image in enumerate(clip.frames):
            cv2.imwrite(str(folder / f"f{k:03d}.png"), image)
        cam = save_camera(clip.camera, Path(tmp) / "cam.json")
        rows = list(head_rig_search(folder, TrackOptions(head="markers3", camera=str(cam))))
    posed = next(k for k, (_, pose, _) in enumerate(rows) if pose.found and k >= 20)
    lost = next((k for k, (_, pose, _) in enumerate(rows) if not pose.found and k >= 10), posed)
    tiles = []
    for k in (posed, lost):
        frame, pose, search = rows[k]
        tile = draw_rig_search(frame.image, pose, search)
        cv2.putText(tile, f"frame {k}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2,
                    cv2.LINE_AA)
        tiles.append(cv2.resize(tile, (tile.shape[1] * 2 // 3, tile.shape[0] * 2 // 3),
                                interpolation=cv2.INTER_AREA))
    picture = np.hstack([tiles[0], np.full((tiles[0].shape[0], 8, 3), 255, np.uint8), tiles[1]])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT), picture, [cv2.IMWRITE_JPEG_QUALITY, 85])
    print(f"wrote {OUT} (frames {posed} and {lost})")


if __name__ == "__main__":
    main()
