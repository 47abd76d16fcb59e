"""One export path for every front end (#18): ``mocap2anim export``, batch files and the demo call
``mocap2anim.export.take_export.export_take``; the add-on keys through the same keying code
(``tests/test_blender.py::test_operator_and_blend_writer_give_identical_keys``).
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import pytest

from mocap2anim.batch import load_batch, run_job
from mocap2anim.cli import main
from mocap2anim.errors import InputError
from mocap2anim.export.take_export import ExportSpec
from mocap2anim.track import TrackOptions

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "demo"
RIG = ROOT / "rigs" / "head_rig.usda"


@pytest.mark.slow
def test_demo_cli_and_batch_write_byte_identical_usd(tmp_path):
    from mocap2anim.demo import run_demo

    run_demo(tmp_path / "demo", progress=False)
    demo_usd = (tmp_path / "demo" / "demo.usda").read_bytes()
    (tmp_path / "cli").mkdir()
    assert main(["export", str(tmp_path / "demo" / "take.json"), "-o", str(tmp_path / "cli" / "demo.usda"),
                 "--fps", "24", "--rig", str(RIG)]) == 0
    assert (tmp_path / "cli" / "demo.usda").read_bytes() == demo_usd
    manifest = json.loads((DEMO / "demo.json").read_text())
    batch = tmp_path / "b.toml"
    batch.write_text(f"""
[[take]]
input = "{DEMO / 'demo.mp4'}"
name = "demo"
output_dir = "{tmp_path / 'batch'}"
head = "fiducial"
marker_size_m = {manifest['marker_size_m']}
camera = "{DEMO / 'camera.json'}"
face_markers = "{DEMO / 'layout.json'}"
pupils = true
export = [{{ output = "demo.usda", fps = "24", map = "fap", rig = "{RIG}" }}]
""")
    (job,) = load_batch(batch)
    result = run_job(job)
    assert result["error"] == "", result["error"]
    assert (tmp_path / "batch" / "demo.usda").read_bytes() == demo_usd
    assert (tmp_path / "batch" / "demo.wav").read_bytes() == (tmp_path / "demo" / "demo.wav").read_bytes()


def test_rates_read_alike_in_batch_files_and_on_the_command_line():
    # A batch file's images_fps = 29.97 was 2997/100; the command line reads the NTSC rate it stands for.
    assert TrackOptions.from_mapping({"images_fps": 29.97}).images_fps == Fraction(30000, 1001)
    assert TrackOptions.from_mapping({"images_fps": "29.97"}).images_fps == Fraction(30000, 1001)
    assert TrackOptions.from_mapping({"images_fps": "25"}).images_fps == 25
    assert ExportSpec.from_mapping({"output": "a.usda", "fps": 23.976}).fps == Fraction(24000, 1001)
    with pytest.raises(InputError, match="unknown tracking option"):
        TrackOptions.from_mapping({"images_fsp": 25})


def test_a_batch_mapping_typo_is_reported_like_on_the_command_line(tmp_path, capsys):
    from mocap2anim.frames import write_video

    import numpy as np

    video = write_video(tmp_path / "v.mp4", [np.full((64, 64, 3), 90, np.uint8)] * 10, fps=25)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"map": [{"source": "open_jaw", "target": "jaw_opne"}]}))
    batch = tmp_path / "b.toml"
    batch.write_text(f"""
[[take]]
input = "{video}"
export = [{{ output = "v.usda", map = "{mapping}", rig = "{RIG}" }}]
""")
    (job,) = load_batch(batch)
    result = run_job(job)
    assert "no shape key 'jaw_opne'" in result["error"], result
    assert not (tmp_path / "v.usda").exists()
    # The same on the command line.
    take = tmp_path / "t.json"
    assert main(["track", str(video), "-o", str(take)]) == 0
    capsys.readouterr()
    assert main(["export", str(take), "-o", str(tmp_path
                                                / "w.usda"), "--map", str(mapping), "--rig", str(RIG)]) == 2
    assert "no shape key 'jaw_opne'" in capsys.readouterr().err


def test_bad_export_tables_fail_when_the_batch_file_is_read(tmp_path):
    batch = tmp_path / "b.toml"
    batch.write_text(f"""
[[take]]
input = "{tmp_path / 'x.mp4'}"
export = [{{ output = "v.blend" }}]
""")
    (tmp_path / "x.mp4").write_bytes(b"")
    with pytest.raises(InputError, match=r"export\[0\]: a .blend output needs"):
        load_batch(batch)
