"""The ``.blend`` writer: open a rig, key the animation with :mod:`.keying` (the add-on's code path),
save atomically."""

from __future__ import annotations

import os
from pathlib import Path

import bpy

from ..animation import Animation
from ..atomic import atomic_output, check_output_path
from ..errors import InputError
from .keying import KeyReport, find_rig, key_animation
from .media_strips import add_reference_video, add_sound

__all__ = ["write_blend", "rig_shape_keys", "check_rig_path"]


def check_rig_path(rig_path: str | os.PathLike) -> Path:
    """The rig's path, if it names an existing .blend file (checked before any output is written)."""
    p = Path(rig_path)
    if not p.is_file():
        raise InputError(f"rig {str(rig_path)!r} does not exist")
    if p.suffix.lower() != ".blend":
        raise InputError(f"rig {str(rig_path)!r} is not a .blend file (a .blend output needs a .blend rig)")
    return p


def _open(rig_path: str | os.PathLike) -> None:
    p = check_rig_path(rig_path)
    try:
        bpy.ops.wm.open_mainfile(filepath=str(p.absolute()), load_ui=False)
    except RuntimeError as exc:
        raise InputError(f"rig {str(rig_path)!r} cannot be opened by Blender "
                         f"({str(exc).strip().splitlines()[-1]})") from None


def rig_shape_keys(rig_path: str | os.PathLike) -> tuple[str, ...]:
    """Shape-key names of the mesh :func:`find_rig` picks in a .blend rig."""
    _open(rig_path)
    mesh, _ = find_rig()
    return tuple(mesh.data.shape_keys.key_blocks.keys())


def write_blend(anim: Animation, path: str | os.PathLike, rig_path: str | os.PathLike, force: bool = False,
                start_frame: int = 1, strict: bool = False, media=None) -> KeyReport:
    """Key ``anim`` onto the rig in ``rig_path`` and save the result as ``path``; ``media`` (a
    :class:`mocap2anim.media.MediaFiles` written beside ``path``) adds the take's sound and reference
    video (:mod:`.media_strips`).

    Raises
    ------
    InputError, OutputError
    """
    check_output_path(path, force)
    _open(rig_path)
    mesh, armature = find_rig()
    report = key_animation(anim, mesh, armature, start_frame=start_frame, strict=strict)
    if media is not None:
        scene = bpy.context.scene
        if media.sound is not None:
            add_sound(scene, media.sound.path, start_frame + media.sound.frame_offset)
        if media.reference is not None:
            add_reference_video(scene, media.reference, start_frame, target=mesh)
    with atomic_output(path, force) as tmp:
        bpy.context.preferences.filepaths.save_version = 0
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), compress=True, relative_remap=False, copy=True)
    return report
