"""Import boundaries (the design notes' ``../shared/DESIGN.md``, and the README's layout), checked by
importing with the forbidden packages made unimportable."""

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
              "mocap2anim.gaze", "mocap2anim.fdp", "mocap2anim.export.take_export", "mocap2anim.rates",
              "mocap2anim.spool", "mocap2anim.rotation_spline"]
# Everything else may use cv2/scipy/av, but never bpy or pxr.
NO_DCC = ["mocap2anim.frames", "mocap2anim.track", "mocap2anim.cli", "mocap2anim.camera",
          "mocap2anim.head.fiducial", "mocap2anim.head.pattern_ecc", "mocap2anim.head.tag_board",
          "mocap2anim.json_files",
          "mocap2anim.head.three_point", "mocap2anim.markers.segment", "mocap2anim.markers.face_tracker",
          "mocap2anim.eyes.pupils", "mocap2anim.media", "mocap2anim.aruco", "mocap2anim.landmarks.tracker",
          "mocap2anim.landmarks.facemesh", "mocap2anim.landmarks.table"]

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
    allowed = set(NUMPY_ONLY) | {"mocap2anim.blender", "mocap2anim.blender.keying",
                                 "mocap2anim.blender.media_strips"}
    assert set(names) <= allowed, sorted(set(names) - allowed)


def test_the_blocker_blocks():
    r = _run(["numpy"], ["mocap2anim.take"])
    assert r.returncode != 0 and "blocked" in r.stderr


def test_pxr_only_in_the_usd_writer_and_bpy_only_in_the_blender_package():
    r = _run(["bpy"], ["mocap2anim.export.usd"])
    assert r.returncode == 0, r.stderr
    r = _run(["pxr"],
             ["mocap2anim.blender.keying", "mocap2anim.blender.blend_writer",
              "mocap2anim.blender.media_strips"])
    if "No module named 'bpy'" in r.stderr:
        pytest.skip("bpy is not installed here")
    assert r.returncode == 0, r.stderr


def _import_graph() -> dict[str, set[str]]:
    """Every package module -> the package modules it imports (at any level of the file)."""
    import ast

    pkg = Path(__file__).resolve().parents[1] / "mocap2anim"
    names = {}
    for f in pkg.rglob("*.py"):
        rel = f.relative_to(pkg.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        names[".".join(parts)] = f
    graph = {}
    for mod, f in names.items():
        is_pkg = f.name == "__init__.py"
        here = mod.split(".") if is_pkg else mod.split(".")[:-1]
        found = set()
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.ImportFrom):
                base = here[: len(here) - node.level + 1] if node.level else []
                stem = ".".join(base + ([node.module] if node.module else []))
                targets = [stem] + [f"{stem}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            found |= {t for t in targets if t in names and t != mod}
        graph[mod] = found
    return graph


def test_the_package_has_no_import_cycle():
    graph = _import_graph()
    # Packages' __init__ files that only re-export are not edges back (there are none with code here).
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if n == m.rsplit(".", 1)[0]:          # a module importing its own package's __init__
                continue
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_trackers_name_points_without_the_fap_layer():
    graph = _import_graph()
    fap_layer = {"mocap2anim.mpeg4", "mocap2anim.retarget", "mocap2anim.animation", "mocap2anim.timeline"}
    for m, deps in graph.items():
        if m.split(".")[1:2] and m.split(".")[1] in ("head", "markers", "eyes"):
            assert not deps & fap_layer, (m, sorted(deps & fap_layer))
