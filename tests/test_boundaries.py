"""Import boundaries of DESIGN.md, checked by importing with the forbidden packages made unimportable."""

from __future__ import annotations

import subprocess
import sys

import pytest
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Modules on the take-to-animation path: numpy and the standard library only (Blender's Python).
NUMPY_ONLY = ["mocap2anim", "mocap2anim.take", "mocap2anim.timestamps", "mocap2anim.atomic",
              "mocap2anim.errors", "mocap2anim.progress", "mocap2anim.axes",
              "mocap2anim.timeline", "mocap2anim.mpeg4", "mocap2anim.retarget", "mocap2anim.animation",
              "mocap2anim.gaze"]
# Everything else may use cv2/scipy/av, but never bpy or pxr.
NO_DCC = ["mocap2anim.frames", "mocap2anim.track", "mocap2anim.cli", "mocap2anim.camera", "mocap2anim.head.fiducial",
          "mocap2anim.head.three_point", "mocap2anim.markers.segment", "mocap2anim.markers.face_tracker",
          "mocap2anim.eyes.pupils", "mocap2anim.media"]

BLOCKER = """
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'{name} is blocked by the boundary test')
BLOCKED = set(sys.argv[1].split(','))
sys.meta_path.insert(0, Block())
import importlib
for m in sys.argv[2].split(','):
    importlib.import_module(m)
loaded = sorted({n.split('.')[0] for n in sys.modules} & BLOCKED)
assert not loaded, loaded
"""


def _run(blocked: list[str], modules: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER, ",".join(blocked), ",".join(modules)],
                          capture_output=True, text=True)


@pytest.mark.parametrize("module", NUMPY_ONLY)
def test_take_path_needs_numpy_only(module):
    r = _run(["cv2", "scipy", "av", "pxr", "bpy", "matplotlib"], [module])
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("module", NO_DCC)
def test_no_bpy_or_pxr_outside_the_writers(module):
    r = _run(["pxr", "bpy"], [module])
    assert r.returncode == 0, r.stderr


def test_the_addon_bundles_what_it_imports_and_only_numpy_only_modules():
    sys.path.insert(0, str(ROOT / "blender_addon"))
    from build_zip import bundled_modules

    mods = bundled_modules()
    assert "gaze.py" in mods and "animation.py" in mods and "blender/keying.py" in mods
    names = ["mocap2anim." + m[:-3].replace("/", ".").removesuffix(".__init__") for m in mods]
    names = [n.removesuffix(".__init__") if n != "mocap2anim.__init__" else "mocap2anim" for n in names]
    allowed = set(NUMPY_ONLY) | {"mocap2anim.blender", "mocap2anim.blender.keying", "mocap2anim.blender.media_strips"}
    assert set(names) <= allowed, sorted(set(names) - allowed)


def test_the_blocker_blocks():
    r = _run(["numpy"], ["mocap2anim.take"])
    assert r.returncode != 0 and "blocked" in r.stderr


def test_pxr_only_in_the_usd_writer_and_bpy_only_in_the_blender_package():
    r = _run(["bpy"], ["mocap2anim.export.usd"])
    assert r.returncode == 0, r.stderr
    r = _run(["pxr"], ["mocap2anim.blender.keying", "mocap2anim.blender.blend_writer", "mocap2anim.blender.media_strips"])
    if "No module named 'bpy'" in r.stderr:
        pytest.skip("bpy is not installed here")
    assert r.returncode == 0, r.stderr
