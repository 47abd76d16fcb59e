"""A stylised CG character: the sample rig (``rigs/head_rig.blend``: an egg-shaped head, painted brows,
eyeballs with iris and pupil, lids that shut by shape key) animated by its own bones and shape keys and
rendered with Blender's Workbench on a photograph, with its pupils' true positions.

The truth comes from Blender alone: each pupil is the centre of the eye mesh's pupil faces, carried by
the evaluated eye bone and projected by the scene's camera (``world_to_camera_view``); nothing from the
library's eye models. :func:`cached_rig_clip` renders once per version of this file and the rig.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np
import render3d

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "rigs" / "head_rig.blend"
W, H, FPS = 640, 480, 30
CAMERA_DISTANCE_M, LENS_MM = 0.85, 50.0


def performance(n: int = 40) -> dict[str, np.ndarray]:
    """Still for 10 frames (the tracker's neutral), then the eyes look about (yaw +-20, pitch +-8 deg),
    the head turns to 20 deg and rolls 8, and the lids shut for a blink; per frame (n,) or (n, 2)."""
    k = np.arange(n, dtype=float)
    on = np.clip((k - 10) / 5, 0, 1)
    gaze = np.column_stack([20 * np.sin((k - 10) / 4.0), 8 * np.sin((k - 10) / 5.5)]) * on[:, None]
    head = np.column_stack([20 * np.sin((k - 10) / 9.0) * on, 8 * np.sin((k - 10) / 7.0) * on])
    closure = np.zeros(n)
    closure[24:31] = [0.5, 0.85, 1, 1, 1, 0.85, 0.5]
    return {"gaze_deg": gaze, "head_deg": head, "closure": closure}


def _scene(bpy):
    import skimage.data

    bpy.ops.wm.open_mainfile(filepath=str(RIG))
    sc = render3d.workbench(bpy.context.scene)      # the rig's flat colours, the backdrop's picture
    arm = bpy.data.objects["FaceRig"]
    # Between the eyes, in front: the head joint's place moved up to the eyes (the camera looks along +y).
    centre = np.array(arm.matrix_world @ arm.data.bones["head"].head_local) + np.array([0.0, 0.0, 0.03])
    cam = bpy.data.objects.new("TestCamera", bpy.data.cameras.new("TestCamera"))
    sc.collection.objects.link(cam)
    sc.camera = cam
    cam.data.lens, cam.data.sensor_width, cam.data.sensor_fit = LENS_MM, 36.0, "HORIZONTAL"
    cam.location = tuple(centre + [0.0, -CAMERA_DISTANCE_M, 0.0])
    cam.rotation_euler = (np.pi / 2, 0, 0)
    # A photograph 0.6 m behind the head, filling the view.
    rgb = skimage.data.rocket().astype(np.float64) / 255.0
    d = CAMERA_DISTANCE_M + 0.6
    hw = 18.0 / LENS_MM * d * 1.1
    hh = hw * rgb.shape[0] / rgb.shape[1]
    y = centre[1] - CAMERA_DISTANCE_M + d
    corners = np.array([(centre[0] + sx * hw, y, centre[2] + sz * hh)
                        for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    ob = render3d._mesh(bpy, "Backdrop", corners, [(0, 1, 2, 3)], uvs)
    ob.data.materials.append(render3d._material(bpy, "Backdrop", render3d._image(bpy, "Backdrop", rgb)))
    return sc, cam


def _glasses(bpy, arm) -> None:
    """The performer's round glasses with their reflections (``render3d._build_glasses``), carried by the
    rig's head bone: its head's eye centres (+-31 mm, 25 mm behind the frame) put on the rig's (+-32 mm)
    by a uniform scale, so the frame stands 14 mm in front of the rig's eyeballs."""
    rest = np.array([np.array(arm.matrix_world @ arm.data.bones[b].head_local) for b in ("eye_L", "eye_R")])
    theirs = render3d.eye_centres()
    scale = float(np.linalg.norm(rest[0] - rest[1]) / np.linalg.norm(theirs[0] - theirs[1]))
    shift = rest.mean(axis=0) - scale * theirs.mean(axis=0)
    mount = bpy.data.objects.new("GlassesMount", None)
    bpy.context.scene.collection.objects.link(mount)
    mount.parent, mount.parent_type, mount.parent_bone = arm, "BONE", "head"
    bpy.context.view_layer.update()
    from mathutils import Matrix

    placed = np.diag([scale, scale, scale, 1.0])
    placed[:3, 3] = shift
    mount.matrix_world = Matrix(placed.tolist())
    render3d._build_glasses(bpy, mount)


def _pupil_px(bpy, sc, cam, eye) -> np.ndarray:
    """The centre of ``eye``'s pupil faces, as the camera sees it, in OpenCV pixels (centres at integers)."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    ev = eye.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.data
    pupil = [i for i, m in enumerate(me.materials) if m.name.startswith("pupil")][0]
    verts = {v for p in me.polygons if p.material_index == pupil for v in p.vertices}
    local = np.mean([np.array(me.vertices[v].co) for v in verts], axis=0)
    uvw = world_to_camera_view(sc, cam, ev.matrix_world @ Vector(local.tolist()))
    return np.array([uvw.x * W - 0.5, (1 - uvw.y) * H - 0.5])


def render_rig_clip(folder: str | os.PathLike, n: int = 40, noise: float = 2.0, seed: int = 3,
                    glasses: bool = False):
    """Render the rig's performance into ``folder/clip.mp4`` and ``folder/truth.json``, the character
    wearing the performer's round glasses if ``glasses``; returns the folder. Truth: pupils_left_px /
    pupils_right_px (the subject's own), eyes_open, blink, head_deg."""
    import bpy
    from mathutils import Euler

    from mocap2anim.frames import write_video

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    perf = performance(n)
    sc, cam = _scene(bpy)
    arm = bpy.data.objects["FaceRig"]
    if glasses:
        _glasses(bpy, arm)
    keys = bpy.data.objects["Head"].data.shape_keys.key_blocks
    still = folder / "frame.png"
    sc.render.filepath = str(still)
    rng = np.random.default_rng(seed)
    frames, left, right = [], [], []
    for k in range(n):
        yaw, roll = np.deg2rad(perf["head_deg"][k])
        arm.pose.bones["head"].rotation_mode = "XYZ"
        arm.pose.bones["head"].rotation_euler = Euler((0.0, roll, yaw))
        gy, gp = np.deg2rad(perf["gaze_deg"][k])
        for side in ("eye_L", "eye_R"):
            arm.pose.bones[side].rotation_mode = "XYZ"
            arm.pose.bones[side].rotation_euler = Euler((-gp, 0.0, gy))
        for name in ("close_t_l_eyelid", "close_t_r_eyelid"):
            keys[name].value = float(perf["closure"][k])
        bpy.context.view_layer.update()
        bpy.ops.render.render(write_still=True)
        img = cv2.imread(str(still)).astype(np.float64)
        frames.append(np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8))
        left.append(_pupil_px(bpy, sc, cam, bpy.data.objects["Eye_L"]).tolist())
        right.append(_pupil_px(bpy, sc, cam, bpy.data.objects["Eye_R"]).tolist())
    write_video(folder / "clip.mp4", frames, fps=FPS, crf=18)
    truth = {"pupils_left_px": left, "pupils_right_px": right,
             "eyes_open": (perf["closure"] < 0.4).tolist(), "blink": (perf["closure"] >= 0.95).tolist(),
             "head_deg": perf["head_deg"].tolist(), "gaze_deg": perf["gaze_deg"].tolist()}
    (folder / "truth.json").write_text(json.dumps(truth))
    return folder


def cached_rig_clip(cache_root: str | os.PathLike, glasses: bool = False) -> tuple[Path, dict]:
    """(video, truth) of :func:`render_rig_clip`, rendered once per version of this file, the rig and
    the performer's glasses (``render3d``) when worn, in ``cache_root/rig-<hash>`` (``rig-glasses-``)."""
    source = Path(__file__).read_bytes() + RIG.read_bytes()
    if glasses:
        source += Path(render3d.__file__).read_bytes() + b"glasses"
    key = hashlib.sha1(source).hexdigest()[:12]
    folder = Path(cache_root) / f"{'rig-glasses' if glasses else 'rig'}-{key}"
    with render3d.cache_lock(folder):
        if not ((folder / "truth.json").exists() and (folder / "clip.mp4").exists()):
            render_rig_clip(folder, glasses=glasses)
    return folder / "clip.mp4", json.loads((folder / "truth.json").read_text())
