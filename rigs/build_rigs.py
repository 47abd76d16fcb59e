"""Build the sample rig: a stylised head with one shape key per FAP the trackers drive, the ARKit
alias set, and eyes.

    python rigs/build_rigs.py [-o rigs/] [--usd-only]

Writes ``head_rig.usda`` (UsdSkel: a SkelRoot with the Skeleton ``Skel`` — joints head, head/eye_L,
head/eye_R — a head mesh with BlendShape targets named by FAP, and two eye meshes bound to the eye
joints) and ``head_rig.blend`` (the same mesh with the same shape keys, an armature with the same
bones, eyes parented to their bones), both from one geometry, so they match. The ARKit-named shapes are combinations of the FAP shapes
(see ``mocap2anim.retarget``'s ARKit preset), so the rig works with ``--map fap`` and ``--map arkit``.

Geometry: metres, Y up (USD) / Z up (Blender), the face looking along +z (USD) / -y (Blender, the
front view). Meshes hold world-space points; in Blender they are parented to their bones with the
parent inverse that keeps them in place, so a bone's rotation turns them about the bone's head. A shape key moves the vertices around its feature point along the FAP's direction by
the FAP's full-scale value times the rig's own FAPU (so weight 1 = full scale, see
``mocap2anim.retarget.FAP_FULL_SCALE``); bidirectional FAPs get ``slider_min = -1`` in Blender.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mocap2anim.mpeg4 import FAP_BY_NAME, FAPS  # noqa: E402
from mocap2anim.retarget import _ARKIT, FAP_FULL_SCALE  # noqa: E402

HEAD_CENTRE = np.array([0.0, 1.6, 0.0])         # USD, the head joint
HEAD_RADII = np.array([0.075, 0.105, 0.09])      # half width, half height, half depth
EYE_OFFSET = np.array([0.032, 0.03, 0.07])      # left eye (+x is the face's left) from the head joint
EYE_RADIUS = 0.012
#: The rig's FAPUs (metres / 1024): eye separation 64 mm, mouth width 50 mm, mouth-nose 20 mm, ...
RIG_FAPU = {"ES": 0.064 / 1024, "MW": 0.05 / 1024, "MNS": 0.02 / 1024, "ENS": 0.04 / 1024,
            "IRISD": 0.011 / 1024}
#: Feature points on the face surface, as (x, y) in head-joint space (metres; +x the face's left).
FDP_XY = {
    "2.1": (0.0, -0.085), "2.2": (0.0, -0.048), "2.3": (0.0, -0.050), "2.4": (0.022, -0.049),
    "2.5": (-0.022, -0.049), "2.10": (0.0, -0.095),
    "3.1": (0.032, 0.036), "3.2": (-0.032, 0.036), "3.3": (0.032, 0.024), "3.4": (-0.032, 0.024),
    "4.1": (0.012, 0.058), "4.2": (-0.012, 0.058), "4.3": (0.032, 0.064), "4.4": (-0.032, 0.064),
    "4.5": (0.052, 0.058), "4.6": (-0.052, 0.058),
    "5.1": (0.05, -0.02), "5.2": (-0.05, -0.02), "5.3": (0.042, 0.0), "5.4": (-0.042, 0.0),
    "8.1": (0.0, -0.043), "8.2": (0.0, -0.058), "8.3": (0.025, -0.049), "8.4": (-0.025, -0.049),
    "8.5": (0.012, -0.044), "8.6": (-0.012, -0.044), "8.7": (0.012, -0.056), "8.8": (-0.012, -0.056),
    "9.1": (0.012, -0.022), "9.2": (-0.012, -0.022), "9.3": (0.0, -0.012),
}
FALLOFF_M = 0.012


def rig_faps() -> list[str]:
    """FAPs with a shape key on the rig: every FAP with a feature point on the face and an in-plane axis."""
    return [f.name for f in FAPS if f.fdp in FDP_XY and np.any(f.axis[:2]) and f.name in FAP_FULL_SCALE]


def _sphere(rows: int, cols: int):
    """A UV sphere of unit radius: points (V, 3), quads/triangles as (counts, indices)."""
    pts = [(0.0, 1.0, 0.0)]
    for r in range(1, rows):
        phi = np.pi * r / rows
        for c in range(cols):
            th = 2 * np.pi * c / cols
            pts.append((np.sin(phi) * np.sin(th), np.cos(phi), np.sin(phi) * np.cos(th)))
    pts.append((0.0, -1.0, 0.0))
    counts, idx = [], []
    for c in range(cols):
        counts.append(3)
        idx += [0, 1 + (c + 1) % cols, 1 + c]
    for r in range(rows - 2):
        for c in range(cols):
            a = 1 + r * cols + c
            b = 1 + r * cols + (c + 1) % cols
            counts.append(4)
            idx += [a, b, b + cols, a + cols]
    last = len(pts) - 1
    base = 1 + (rows - 2) * cols
    for c in range(cols):
        counts.append(3)
        idx += [last, base + c, base + (c + 1) % cols]
    return np.array(pts), np.array(counts), np.array(idx)


def head_geometry() -> dict:
    """Everything both rig files are built from (USD axes, head-joint space for the head)."""
    unit, counts, idx = _sphere(40, 56)
    head = unit * HEAD_RADII
    offsets = {}
    for name in rig_faps():
        fap = FAP_BY_NAME[name]
        fx, fy = FDP_XY[fap.fdp]
        front = head[:, 2] > 0
        d2 = (head[:, 0] - fx) ** 2 + (head[:, 1] - fy) ** 2
        weight = np.where(front, np.exp(-d2 / (2 * FALLOFF_M ** 2)), 0.0)
        weight[weight < 1e-3] = 0.0          # local deformation: sparse targets, small files
        amplitude = FAP_FULL_SCALE[name] * RIG_FAPU[fap.unit]
        offsets[name] = weight[:, None] * fap.axis[None, :] * amplitude
    bidirectional = {n: FAP_BY_NAME[n].bidirectional for n in offsets}
    # The ARKit alias set: each ARKit shape is the combination of FAP shapes the ARKit preset maps to it
    # (a sign of -1 is the FAP's opposite direction), so --map arkit drives this rig as well.
    for target, sources in _ARKIT.items():
        parts = [sign * offsets[src] for src, sign in sources if src in offsets]
        if parts and "eyeLook" not in target:      # eye looks are the eye bones' job on this rig
            offsets[target] = np.sum(parts, axis=0)
            bidirectional[target] = False
    eye, e_counts, e_idx = _sphere(12, 16)
    return {"head_points": head, "counts": counts, "indices": idx, "offsets": offsets,
            "eye_points": eye * EYE_RADIUS, "eye_counts": e_counts, "eye_indices": e_idx,
            "bidirectional": bidirectional}


def write_usd_rig(path: Path) -> Path:
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    g = head_geometry()
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, "/Face")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Face/Skel")
    joints = ["head", "head/eye_L", "head/eye_R"]
    skel.CreateJointsAttr(joints)
    eye_r = EYE_OFFSET * [-1, 1, 1]
    local = [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*HEAD_CENTRE)), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*EYE_OFFSET)),
             Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*eye_r))]
    world = [local[0], local[1] * local[0], local[2] * local[0]]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(local))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(world))

    def mesh(path_, points_world, counts, indices, joint):
        m = UsdGeom.Mesh.Define(stage, path_)
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points_world.astype(np.float32)))
        m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
        m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        lo, hi = points_world.min(axis=0), points_world.max(axis=0)
        m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]))
        binding = UsdSkel.BindingAPI.Apply(m.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([joint]))
        binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
        return m, binding

    head, binding = mesh("/Face/Head", g["head_points"] + HEAD_CENTRE, g["counts"], g["indices"], 0)
    names = list(g["offsets"])
    targets = []
    for name in names:
        shape = UsdSkel.BlendShape.Define(stage, head.GetPath().AppendChild(name))
        moved = np.flatnonzero(np.abs(g["offsets"][name]).max(axis=1) > 0)      # sparse targets
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(g["offsets"][name][moved].astype(np.float32)))
        shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moved.astype(np.int32)))
        targets.append(shape.GetPath())
    binding.CreateBlendShapesAttr(names)
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    mesh("/Face/Eye_L", g["eye_points"] + HEAD_CENTRE + EYE_OFFSET, g["eye_counts"], g["eye_indices"], 1)
    mesh("/Face/Eye_R", g["eye_points"] + HEAD_CENTRE + eye_r, g["eye_counts"], g["eye_indices"], 2)
    stage.GetRootLayer().Save()
    return path


def usd_to_blender(p: np.ndarray) -> np.ndarray:
    """USD (Y up, face along +z) -> Blender (Z up, face along -y)."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def write_blend_rig(path: Path) -> Path:
    import bpy

    g = head_geometry()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0      # no .blend1 backup beside the rig
    scene = bpy.context.scene

    def make_mesh(name, points, counts, indices):
        me = bpy.data.meshes.new(name)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        me.vertices.add(len(points))
        me.vertices.foreach_set("co", usd_to_blender(points).ravel())
        me.loops.add(len(indices))
        me.loops.foreach_set("vertex_index", indices)
        me.polygons.add(len(counts))
        me.polygons.foreach_set("loop_start", starts)
        me.polygons.foreach_set("loop_total", counts)
        me.update()
        me.validate()
        ob = bpy.data.objects.new(name, me)
        scene.collection.objects.link(ob)
        return ob

    arm_data = bpy.data.armatures.new("FaceRig")
    arm = bpy.data.objects.new("FaceRig", arm_data)
    scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    centre = usd_to_blender(HEAD_CENTRE)
    bones = {"head": (centre, centre + [0, 0, 0.12])}
    for side, sign in (("eye_L", 1), ("eye_R", -1)):
        pos = usd_to_blender(HEAD_CENTRE + EYE_OFFSET * [sign, 1, 1])
        bones[side] = (pos, pos + [0, -0.03, 0])          # eye bones point forward (-y)
    for name, (head_pt, tail_pt) in bones.items():
        b = arm_data.edit_bones.new(name)
        b.head, b.tail = head_pt, tail_pt
    for side in ("eye_L", "eye_R"):
        arm_data.edit_bones[side].parent = arm_data.edit_bones["head"]
    bpy.ops.object.mode_set(mode="OBJECT")

    head = make_mesh("Head", g["head_points"] + HEAD_CENTRE, g["counts"], g["indices"])
    head.parent, head.parent_type, head.parent_bone = arm, "BONE", "head"
    head.matrix_parent_inverse = (arm.matrix_world @ arm.pose.bones["head"].matrix
                                  @ _translation(0, arm_data.bones["head"].length, 0)).inverted()
    head.shape_key_add(name="Basis", from_mix=False)
    basis = usd_to_blender(g["head_points"] + HEAD_CENTRE)
    for name, off in g["offsets"].items():
        kb = head.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", (basis + usd_to_blender(off)).ravel())
        kb.slider_min = -1.0 if g["bidirectional"][name] else 0.0
        kb.value = 0.0            # new keys come at 1.0: the rig must open at rest, every shape off
    for side, sign in (("eye_L", 1), ("eye_R", -1)):
        eye = make_mesh(side.replace("eye", "Eye"), g["eye_points"] + HEAD_CENTRE + EYE_OFFSET * [sign, 1, 1],
                        g["eye_counts"], g["eye_indices"])
        eye.parent, eye.parent_type, eye.parent_bone = arm, "BONE", side
        eye.matrix_parent_inverse = (arm.matrix_world @ arm.pose.bones[side].matrix
                                     @ _translation(0, arm_data.bones[side].length, 0)).inverted()
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    return path


def _translation(x, y, z):
    import mathutils

    return mathutils.Matrix.Translation((x, y, z))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(Path(__file__).resolve().parent), help="output folder")
    parser.add_argument("--usd-only", action="store_true", help="skip the .blend (no bpy needed)")
    args = parser.parse_args()
    out = Path(args.output)
    print(f"wrote {write_usd_rig(out / 'head_rig.usda')}")
    if not args.usd_only:
        print(f"wrote {write_blend_rig(out / 'head_rig.blend')}")


if __name__ == "__main__":
    main()
