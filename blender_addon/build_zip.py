"""Build the installable Blender extension zip, with the numpy-only parts of mocap2anim bundled.

    python blender_addon/build_zip.py [-o dist/mocap2anim-blender.zip]

Install it in Blender from disk (Edit > Preferences > Get Extensions > Install from Disk), or with
``blender --command extension install-file -r user_default dist/mocap2anim-blender.zip``. No network.
"""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "blender_addon"
#: The library modules the add-on needs: the take-to-animation path (numpy only) and the keying.
BUNDLED = ["__init__.py", "errors.py", "atomic.py", "timestamps.py", "take.py", "axes.py", "timeline.py",
           "mpeg4.py", "retarget.py", "animation.py", "blender/__init__.py", "blender/keying.py"]


def build(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(ADDON / "blender_manifest.toml", "blender_manifest.toml")
        z.write(ADDON / "__init__.py", "__init__.py")
        for rel in BUNDLED:
            z.write(ROOT / "mocap2anim" / rel, f"mocap2anim/{rel}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(ROOT / "dist" / "mocap2anim-blender.zip"))
    args = parser.parse_args()
    print(f"wrote {build(Path(args.output))}")


if __name__ == "__main__":
    main()
