"""The take data model and its JSON file."""

from __future__ import annotations

import gc
import json
from fractions import Fraction

import numpy as np
import pytest

from mocap2anim.errors import InputError, OutputError, TakeFormatError
from mocap2anim.take import (HeadTrack, MarkerTracks, PupilTracks, SourceInfo, Take, describe_take,
                             load_take, parse_fps, save_take, take_from_dict, take_to_dict)
from mocap2anim.timestamps import Gap, TimingFindings


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def make_take(rng, T=50, N=3) -> Take:
    time_s = np.cumsum(rng.uniform(0.02, 0.05, T)) + 0.5
    valid = rng.random(T) > 0.2
    quat = random_quats(rng, T)
    quat[~valid] = np.nan
    euler = rng.uniform(-90, 90, (T, 3))
    euler[~valid] = np.nan
    trans = rng.normal(size=(T, 3))
    trans[~valid] = np.nan
    err = rng.uniform(0, 2, T)
    err[~valid] = np.nan
    half = rng.normal(size=(T, 3, 3))
    precision = half @ half.transpose(0, 2, 1) * 1e4
    precision[~valid] = np.nan
    visible = rng.random((T, N)) > 0.1
    xy = rng.uniform(0, 640, (T, N, 2))
    xy[~visible] = np.nan
    left, right = rng.uniform(0, 640, (T, 2)), rng.uniform(0, 640, (T, 2))
    blink = rng.random(T) > 0.9
    left[blink] = np.nan
    right[blink] = np.nan
    gl, gr = rng.uniform(-20, 20, (T, 2)), rng.uniform(-20, 20, (T, 2))
    source = SourceInfo(uri="clip.mp4", kind="video", width_px=640, height_px=480, frame_count=T,
                        fps_nominal=Fraction(30000, 1001), codec="h264",
                        timing=TimingFindings(vfr=True, gaps=(Gap(7, 0.7, 0.9, 5),), duplicates=(3,),
                                              median_interval_s=0.033))
    return Take(source=source, time_s=time_s,
                head=HeadTrack("fiducial", quat, euler, valid, trans, err, rotation_precision=precision),
                markers=MarkerTracks(("8.4", "8.3", "2.1")[:N], xy, visible),
                pupils=PupilTracks(left, right, gl, gr, blink),
                options={"track": {"head": "fiducial"}})


def assert_takes_equal(a: Take, b: Take):
    assert a.source == b.source
    np.testing.assert_array_equal(a.time_s, b.time_s)
    for block, fields in (("head", ("quat_wxyz", "euler_deg", "valid", "translation_m", "error_px",
                                    "rotation_precision")),
                          ("markers", ("xy_px", "visible")),
                          ("pupils", ("left_px", "right_px", "gaze_left_deg", "gaze_right_deg", "blink"))):
        for f in fields:
            np.testing.assert_array_equal(getattr(getattr(a, block), f), getattr(getattr(b, block), f))
    assert a.head.method == b.head.method and a.markers.names == b.markers.names
    assert dict(a.options) == dict(b.options)


def test_take_round_trips_through_json_unchanged(tmp_path, rng):
    take = make_take(rng)
    path = save_take(take, tmp_path / "take.json")
    again = load_take(path)
    assert_takes_equal(take, again)
    # and once more: the file itself is stable
    save_take(again, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == path.read_text()


@pytest.mark.parametrize("collecting", [True, False])
def test_reading_and_writing_json_leave_the_garbage_collector_as_they_found_it(tmp_path, rng, collecting):
    """The JSON reader and writer pause Python's cyclic collector while they build or encode a long
    take's lists; afterwards it is on or off as it was, after a good file, a broken one and a write."""
    (tmp_path / "broken.json").write_text('{"format": "mocap2anim.take", "version": 1, "time_s": [0.0,')
    was = gc.isenabled()
    try:
        gc.enable() if collecting else gc.disable()
        path = save_take(make_take(rng), tmp_path / "take.json")
        assert gc.isenabled() == collecting
        load_take(path)
        assert gc.isenabled() == collecting
        with pytest.raises(InputError, match="not valid JSON"):
            load_take(tmp_path / "broken.json")
        assert gc.isenabled() == collecting
    finally:
        gc.enable() if was else gc.disable()


def test_json_uses_the_documented_names(tmp_path, rng):
    doc = json.loads(save_take(make_take(rng), tmp_path / "t.json").read_text())
    assert doc["format"] == "mocap2anim.take" and doc["version"] == 1
    for key in ("uri", "width_px", "height_px", "frame_count", "fps_nominal", "vfr", "gaps", "duplicates"):
        assert key in doc["source"]
    assert doc["source"]["fps_nominal"] == "30000/1001"
    assert set(doc["head"]) >= {"method", "quat_wxyz", "euler_deg", "translation_m", "valid"}
    assert set(doc["markers"]) >= {"names", "xy_px", "visible"}
    assert set(doc["pupils"]) >= {"left_px", "right_px", "gaze_deg", "blink"}
    assert set(doc["pupils"]["gaze_deg"]) == {"left", "right"}
    lost = doc["head"]["valid"].index(False)
    assert doc["head"]["quat_wxyz"][lost] == [None, None, None, None]


def test_arrays_are_read_only(rng):
    take = make_take(rng)
    with pytest.raises(ValueError):
        take.time_s[0] = 1.0
    with pytest.raises(ValueError):
        take.head.quat_wxyz[0, 0] = 1.0


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.update(format="something.else"), "format"),
    (lambda d: d.update(version=2), "version"),
    (lambda d: d.update(version="1"), "version"),
    (lambda d: d["markers"]["xy_px"][4].pop(), "markers.xy_px"),
    (lambda d: d["head"]["quat_wxyz"].pop(), "head"),
    (lambda d: d["frames"]["time_s"].__setitem__(3, None), "frames.time_s"),
    (lambda d: d["head"]["quat_wxyz"].__setitem__(d["head"]["valid"].index(True), [None] * 4),
     "head.quat_wxyz"),
    (lambda d: d["head"]["quat_wxyz"].__setitem__(d["head"]["valid"].index(True), [2, 0, 0, 0]),
     "head.quat_wxyz"),
    (lambda d: d["head"]["valid"].__setitem__(0, 1), "head.valid"),
    (lambda d: d["source"].update(frame_count=7), "source.frame_count"),
    (lambda d: d["source"].pop("uri"), "source.uri"),
    (lambda d: d["markers"].update(names=["8.4", "8.4", "2.1"]), "markers.names"),
    (lambda d: d["pupils"]["blink"].pop(), "pupils"),
    (lambda d: d["source"].update(fps_nominal="fast"), "source.fps_nominal"),
])
def test_bad_documents_name_the_field(rng, mutate, field):
    doc = json.loads(json.dumps(take_to_dict(make_take(rng))))
    mutate(doc)
    with pytest.raises(TakeFormatError) as info:
        take_from_dict(doc)
    assert info.value.field.startswith(field), str(info.value)
    assert field in str(info.value)


def test_existing_output_is_not_replaced_without_force(tmp_path, rng):
    path = tmp_path / "take.json"
    path.write_text("precious")
    with pytest.raises(OutputError):
        save_take(make_take(rng), path)
    assert path.read_text() == "precious"
    save_take(make_take(rng), path, force=True)
    assert load_take(path).frame_count == 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.json"]   # no temporary left


def test_parse_fps():
    assert parse_fps("30000/1001") == Fraction(30000, 1001)
    assert parse_fps("24") == 24 and parse_fps(25) == 25
    assert parse_fps(23.976) == Fraction(24000, 1001) == parse_fps("23.976")
    assert parse_fps("29.97") == Fraction(30000, 1001) and parse_fps(12.5) == Fraction(25, 2)
    for bad in ("0", "-24", "abc", "1/0", float("nan")):
        with pytest.raises(ValueError):
            parse_fps(bad)


def test_describe_take(rng):
    text = describe_take(make_take(rng))
    assert ("fiducial" in text and "8.4" in text and "variable frame rate" in text
            and "gap before frame 7" in text)


# --------------------------------------------------------------------------------------------------
# The binary form (.npz): the same document, the per-frame arrays stored as .npy entries.

def test_binary_take_round_trips_exactly_like_json(rng, tmp_path):
    take = make_take(rng, T=400, N=3)
    as_json = load_take(save_take(take, tmp_path / "t.json"))
    as_npz = load_take(save_take(take, tmp_path / "t.npz"))
    assert take_to_dict(as_npz) == take_to_dict(as_json) == take_to_dict(take)
    for a, b in ((as_npz.markers.xy_px, take.markers.xy_px), (as_npz.head.quat_wxyz, take.head.quat_wxyz),
                 (as_npz.pupils.blink, take.pupils.blink), (as_npz.time_s, take.time_s)):
        np.testing.assert_array_equal(a, b)
    assert (tmp_path / "t.npz").stat().st_size < (tmp_path / "t.json").stat().st_size
    with pytest.raises(OutputError):
        save_take(take, tmp_path / "t.npz")                      # never overwritten without force


def test_broken_binary_takes_say_what_is_wrong(rng, tmp_path, capsys):
    import zipfile

    from mocap2anim.cli import main

    take = make_take(rng)
    good = save_take(take, tmp_path / "good.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    assert main(["info", str(cut)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a readable binary take" in err[0]
    # An entry the document names is missing: the field is named.
    lost = tmp_path / "lost.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(lost, "w") as dst:
        for item in src.infolist():
            if item.filename != "markers.xy_px.npy":
                dst.writestr(item, src.read(item.filename))
    with pytest.raises(TakeFormatError, match=r"markers.xy_px.*does not hold"):
        load_take(lost)
    # Arrays of the wrong shape are caught as in JSON.
    short = tmp_path / "short.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(short, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "frames.time_s.npy":
                import io
                buf = io.BytesIO()
                np.save(buf, take.time_s[:-1])
                data = buf.getvalue()
            dst.writestr(item, data)
    with pytest.raises(TakeFormatError):
        load_take(short)


def test_json_is_written_in_pieces_with_the_same_bytes(rng, tmp_path, monkeypatch):
    import mocap2anim.take as take_module

    monkeypatch.setattr(take_module, "_JSON_ROWS", 7)          # many pieces per array
    take = make_take(rng, T=100, N=3)
    path = save_take(take, tmp_path / "t.json")
    whole = json.dumps(take_to_dict(take), separators=(",", ":"), allow_nan=False) + "\n"
    assert path.read_text(encoding="utf-8") == whole
    assert take_to_dict(load_take(path)) == take_to_dict(take)
