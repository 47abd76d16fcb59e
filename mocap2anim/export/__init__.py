"""Writers: USD (:mod:`.usd`, the only place ``pxr`` is imported). The Blender writer lives in
:mod:`mocap2anim.blender` (the only place ``bpy`` is imported outside the add-on)."""
