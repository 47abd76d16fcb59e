"""mocap2anim: one camera's footage of a face to animation on a shape-key rig or a UsdSkel character.

The pipeline (see ``docs/`` and the README):

frames (:mod:`mocap2anim.frames`) -> trackers -> :class:`mocap2anim.take.Take` -> timeline -> FAPs /
retargeting -> writers (USD, Blender).

Everything from the take onward needs numpy only, so that Blender's own Python can import it.
"""

__version__ = "0.1.0"
