"""Build the installable Blender extension zip, with the numpy-only parts of mocap2anim bundled.

    python blender_addon/build_zip.py [-o dist/mocap2anim-blender.zip]

Install it in Blender from disk (Edit > Preferences > Get Extensions > Install from Disk), or with
``blender --command extension install-file -r user_default dist/mocap2anim-blender.zip``. No network.
"""

from __future__ import annotations

import argparse
import ast
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "blender_addon"
PACKAGE = ROOT / "mocap2anim"
#: What the add-on imports from the library (``blender_addon/__init__.py``); the zip holds these and
#: every package module they import, found by reading their imports, so a new module on the
#: take-to-animation path is bundled without a list to keep.
ROOTS = ["animation.py", "errors.py", "take.py", "timeline.py", "blender/keying.py",
         "blender/media_strips.py"]


def _imports(rel: str) -> set[str]:
    """Package modules (paths relative to ``mocap2anim/``) that ``rel`` imports, relative or absolute."""
    here = Path(rel).parent
    found = set()
    for node in ast.walk(ast.parse((PACKAGE / rel).read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here
                for _ in range(node.level - 1):
                    base = base.parent
                parts = [str(base)] if str(base) != "." else []
                parts += (node.module or "").split(".") if node.module else []
            elif node.module and node.module.split(".")[0] == "mocap2anim":
                parts = node.module.split(".")[1:]
            else:
                continue
            stem = "/".join(p for p in parts if p)
            candidates = [f"{stem}.py", f"{stem}/__init__.py"] if stem else ["__init__.py"]
            # "from . import x" / "from .pkg import mod": the names may be modules too.
            candidates += [f"{stem + '/' if stem else ''}{a.name}.py" for a in node.names]
            found |= {c for c in candidates if (PACKAGE / c).is_file()}
    return found


def bundled_modules() -> list[str]:
    """Every package module the add-on needs (with the ``__init__.py`` of each package on the way)."""
    todo, seen = list(ROOTS), set()
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        todo += sorted(_imports(rel) - seen)
        parent = Path(rel).parent
        while True:
            init = (parent / "__init__.py").as_posix() if str(parent) != "." else "__init__.py"
            if init not in seen:
                todo.append(init)
            if str(parent) == ".":
                break
            parent = parent.parent
    return sorted(seen)


def build(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(ADDON / "blender_manifest.toml", "blender_manifest.toml")
        z.write(ADDON / "__init__.py", "__init__.py")
        for rel in bundled_modules():
            z.write(PACKAGE / rel, f"mocap2anim/{rel}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(ROOT / "dist" / "mocap2anim-blender.zip"))
    args = parser.parse_args()
    print(f"wrote {build(Path(args.output))}")


if __name__ == "__main__":
    main()
