"""mocap2anim for Blender: File > Import > mocap2anim take (.json).

A thin operator over the library: load the take, resample it, map it to the rig's shape keys and key
it in bulk through the same code as ``mocap2anim export -o OUT.blend`` (``mocap2anim.blender.keying``).
Only the numpy parts of mocap2anim are bundled (in ``./mocap2anim``): nothing to pip-install inside
Blender. Typed errors become ``self.report({'ERROR'}, ...)``, never a traceback.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

RATE_POLICIES = [
    ("TAKE", "Set scene rate to the take's", "Change the scene's frame rate to the take's nominal rate"),
    ("SCENE", "Resample onto the scene's rate", "Keep the scene's frame rate and resample the take onto it"),
]
MAPPINGS = [
    ("fap", "MPEG-4 FAP names", "Shape keys named by FAP (the sample rig)"),
    ("arkit", "ARKit 52", "Shape keys named like Apple's ARKit blend shapes"),
    ("FILE", "Mapping file", "A JSON or TOML mapping file"),
]


def _lib():
    """The bundled library (imported lazily so that registering never fails on it)."""
    from .mocap2anim import animation, errors, take
    from .mocap2anim.blender import keying, media_strips
    return animation, errors, take, keying, media_strips


def _scene_fps(scene):
    from .mocap2anim.rates import fps_from_blender

    return fps_from_blender(scene.render.fps, scene.render.fps_base)


def import_take(context, filepath: str, mesh_name: str = "", armature_name: str = "", mapping: str = "fap",
                rate_policy: str = "TAKE", start_frame: int = 1, smoothing_hz: float = 0.0,
                sound: bool = True, reference: bool = True):
    """The operator's work, callable from scripts: returns (the keying report, notes for the user)."""
    animation, errors, take_mod, keying, media_strips = _lib()
    take = take_mod.load_take(filepath)
    if rate_policy == "TAKE":
        fps = take.source.fps_nominal or 30
        if fps.denominator > 1001:       # an average rate of a variable-rate source: the nearest label
            fps = take_mod.parse_fps(float(fps))
    else:
        fps = _scene_fps(context.scene)
    anim = animation.animation_for(take, fps, mapping,
                                   smooth=repr(smoothing_hz) if smoothing_hz > 0 else None)
    mesh, armature = keying.find_rig(mesh_name or None, armature_name or None)
    report = keying.key_animation(anim, mesh, armature, start_frame=start_frame,
                                  strict=mapping not in ("fap", "arkit"), scene=context.scene)
    notes = []
    if (sound or reference) and take.source.kind == "video":
        source = take_mod.find_source(take.source.uri, filepath)
        if source is None:
            notes.append(f"source video {take.source.uri!r} not found: no sound and no reference video")
        else:
            scene = context.scene
            if sound and take.source.audio is None:
                notes.append(f"{source.name} has no audio: no sound")
            elif sound:
                # Blender decodes the video's own audio; its first sample is at the container time the
                # take recorded, which lands on the keys' clock here.
                first = start_frame + (take.source.audio.start_s - anim.grid.start_s) * float(anim.grid.fps)
                media_strips.add_source_sound(scene, source, first)
            if reference:
                media_strips.add_reference_video(scene, source, start_frame, target=mesh, relative=False)
                if take.source.timing.vfr:
                    notes.append("the reference video plays at its nominal rate and drifts from the keys (a "
                                 "variable-rate source); mocap2anim export -o X.blend re-times it")
    return report, notes


class IMPORT_SCENE_OT_mocap2anim_take(bpy.types.Operator, ImportHelper):
    """Import a mocap2anim take as shape-key, head and eye animation on a rig"""

    bl_idname = "import_scene.mocap2anim_take"
    bl_label = "Import mocap2anim take"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json;*.npz", options={"HIDDEN"})
    mesh: StringProperty(name="Mesh",
                         description="Mesh with the shape keys (empty: the one with most shape keys)")
    armature: StringProperty(name="Armature", description="Armature with head / eye bones (empty: the first)")
    mapping: EnumProperty(name="Mapping", items=MAPPINGS, default="fap")
    mapping_file: StringProperty(name="Mapping file", subtype="FILE_PATH")
    rate_policy: EnumProperty(name="Frame rate", items=RATE_POLICIES, default="TAKE")
    start_frame: IntProperty(name="Start frame", default=1)
    smoothing_hz: FloatProperty(name="Smoothing (Hz)", default=0.0, min=0.0,
                                description="Zero-phase One-Euro cut-off in hertz; 0 keeps the raw data")
    sound: BoolProperty(name="Sound", default=True,
                        description="The source video's sound as a sound strip, on the keys' clock")
    reference: BoolProperty(name="Reference video", default=True,
                            description="The source video as a movie strip and behind the camera")

    def invoke(self, context, event):
        # A take dropped on the viewport (the file handler below) has its path set: ask for the options
        # only; from the menu, the file browser.
        return self.invoke_popup(context)

    def execute(self, context):
        errors = _lib()[1]
        mapping = self.mapping
        if mapping == "FILE":
            if not self.mapping_file:
                self.report({"ERROR"}, "choose a mapping file, or the FAP or ARKit mapping")
                return {"CANCELLED"}
            mapping = bpy.path.abspath(self.mapping_file)
        try:
            report, notes = import_take(context, self.filepath, self.mesh, self.armature, mapping,
                                        self.rate_policy,
                                        self.start_frame, self.smoothing_hz, self.sound, self.reference)
        except errors.Mocap2AnimError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, report.summary())
        if report.not_on_rig:
            self.report({"WARNING"}, f"not on the rig: {', '.join(report.not_on_rig)}")
        for note in notes:
            self.report({"WARNING"}, note)
        return {"FINISHED"}


class IO_FH_mocap2anim_take(bpy.types.FileHandler):
    """A take (.json, or the binary .npz) dropped on the 3D viewport imports with the operator above."""

    bl_idname = "IO_FH_mocap2anim_take"
    bl_label = "mocap2anim take"
    bl_import_operator = IMPORT_SCENE_OT_mocap2anim_take.bl_idname
    bl_file_extensions = ".json;.npz"

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"


def menu_import(self, context):
    self.layout.operator(IMPORT_SCENE_OT_mocap2anim_take.bl_idname, text="mocap2anim take (.json, .npz)")


def register():
    bpy.utils.register_class(IMPORT_SCENE_OT_mocap2anim_take)
    bpy.utils.register_class(IO_FH_mocap2anim_take)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    bpy.utils.unregister_class(IO_FH_mocap2anim_take)
    bpy.utils.unregister_class(IMPORT_SCENE_OT_mocap2anim_take)
