"""Blender side: bulk keying of shape keys and bones (:mod:`.keying`) and the ``.blend`` writer
(:mod:`.blend_writer`). The only package of the library that imports ``bpy``."""
