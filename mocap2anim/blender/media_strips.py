"""The take's sound and reference video in a Blender scene: a sound strip and a movie strip in the
sequencer, and the movie behind a reference camera, all on the scene's frames (bpy).

Files are loaded by their absolute paths (Blender reads them to know their length) and then stored as
paths relative to the saved ``.blend`` (``//name``): the writer puts them beside it.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
from mathutils import Vector

__all__ = ["add_sound", "add_source_sound", "add_reference_video", "REFERENCE_CAMERA"]

#: Name of the camera that shows the reference video behind the rig (made when the scene has none).
REFERENCE_CAMERA = "Reference camera"


def _editor(scene):
    return scene.sequence_editor or scene.sequence_editor_create()


def add_sound(scene, wav: str | os.PathLike, frame_start: int, relative: bool = True):
    """A sound strip of ``wav`` whose first sample plays on ``frame_start``; playback then keeps the
    picture in step with the sound (``sync_mode = "AUDIO_SYNC"``). Returns the strip."""
    path = Path(wav).absolute()
    strip = _editor(scene).strips.new_sound("Take sound", str(path), 1, int(frame_start))
    if relative:
        strip.sound.filepath = "//" + path.name
    scene.sync_mode = "AUDIO_SYNC"
    return strip


def add_source_sound(scene, media: str | os.PathLike, first_sample_frame: float):
    """A sound strip of a media file's own audio (Blender decodes it) whose first sample plays at the
    fractional scene frame ``first_sample_frame``: the strip starts on the frame before it and its
    ``sound_offset`` (seconds, a delay) carries the fraction. Kept by its absolute path. Returns the strip."""
    import math

    start = math.floor(first_sample_frame)
    strip = _editor(scene).strips.new_sound("Take sound", str(Path(media).absolute()), 1, int(start))
    fps = scene.render.fps / scene.render.fps_base
    strip.sound_offset = (first_sample_frame - start) / fps
    scene.sync_mode = "AUDIO_SYNC"
    return strip


def _reference_camera(scene, target):
    """The scene's camera, or a new one in front of ``target`` (the rig's mesh) looking at its face."""
    if scene.camera is not None:
        return scene.camera
    data = bpy.data.cameras.new(REFERENCE_CAMERA)
    cam = bpy.data.objects.new(REFERENCE_CAMERA, data)
    scene.collection.objects.link(cam)
    corners = [target.matrix_world @ Vector(c)
               for c in target.bound_box] if target is not None else [Vector()]
    centre = sum(corners, Vector()) / len(corners)
    size = max(max(c[i] for c in corners) - min(c[i] for c in corners) for i in range(3)) or 0.3
    cam.location = centre + Vector((0.0, -3.0 * size, 0.0))       # the rig faces -y (Blender's front view)
    cam.rotation_euler = (1.5707963267948966, 0.0, 0.0)
    scene.camera = cam
    return cam


def add_reference_video(scene, movie: str | os.PathLike, frame_start: int, target=None,
                        relative: bool = True):
    """``movie`` (one picture per scene frame) as a movie strip on the channel above the sound, and behind
    the scene's camera (a new reference camera in front of ``target`` when there is none), starting on
    ``frame_start``; renders keep showing the scene, not the strip. Returns (strip, camera)."""
    path = Path(movie).absolute()
    strip = _editor(scene).strips.new_movie("Take reference", str(path), 2, int(frame_start))
    clip = bpy.data.movieclips.load(str(path))
    clip.frame_start = int(frame_start)
    cam = _reference_camera(scene, target)
    cam.data.show_background_images = True
    bg = cam.data.background_images.new()
    bg.source = "MOVIE_CLIP"
    bg.clip = clip
    bg.alpha = 1.0
    # A movie strip in the sequencer would otherwise become the render: renders show the rig, the
    # sequencer's preview and the camera background the footage (the sound still plays and mixes).
    scene.render.use_sequencer = False
    if relative:
        strip.filepath = "//" + path.name
        clip.filepath = "//" + path.name
    return strip, cam
