"""Batch runs: several generated takes, one broken, re-runs that skip up-to-date takes."""

from __future__ import annotations

import numpy as np

from conftest import index_image
from mocap2anim.batch import load_batch, run_batch
from mocap2anim.cli import main
from mocap2anim.frames import write_video
from mocap2anim.take import load_take


def _batch(tmp_path):
    shots = tmp_path / "shots"
    shots.mkdir()
    for k, n in enumerate((20, 35, 50)):
        write_video(shots / f"take{k}.mp4", (index_image(i) for i in range(n)), np.arange(n) / 30.0)
    (shots / "take9.mp4").write_text("not a video")          # one broken take
    toml = tmp_path / "batch.toml"
    toml.write_text('[defaults]\noutput_dir = "out"\n\n[[take]]\ninput = "shots/*.mp4"\n')
    return toml


def test_local_batch_runs_every_take_and_reports_the_broken_one(tmp_path, capsys):
    toml = _batch(tmp_path)
    assert main(["batch", str(toml), "--jobs", "2"]) == 1               # one failed: non-zero exit
    out = capsys.readouterr()
    assert "take9" in out.out and "is not a video" in out.out and "3 ok, 1 failed" in out.out
    assert "[4/4]" in out.err
    for k, n in enumerate((20, 35, 50)):
        take = load_take(tmp_path / "out" / f"take{k}.json")
        assert take.frame_count == n and take.options["batch"]["name"] == f"take{k}"
    assert not (tmp_path / "out" / "take9.json").exists()


def test_rerun_skips_up_to_date_takes_and_redoes_changed_ones(tmp_path, capsys, monkeypatch):
    toml = _batch(tmp_path)
    (tmp_path / "shots" / "take9.mp4").unlink()
    assert main(["batch", str(toml)]) == 0
    capsys.readouterr()
    write_video(tmp_path / "shots" / "take1.mp4", (index_image(i) for i in range(12)), np.arange(12) / 30.0,
                force=True)
    results = run_batch(load_batch(toml))
    by_name = {r["name"]: r for r in results}
    assert by_name["take0"]["skipped"] and by_name["take2"]["skipped"]
    assert not by_name["take1"]["skipped"] and by_name["take1"]["frames"] == 12
    import mocap2anim
    from mocap2anim.batch import job_hash

    job = load_batch(toml)[0]                  # another version of mocap2anim tracks the take again
    digest = job_hash(job)
    monkeypatch.setattr(mocap2anim, "__version__", mocap2anim.__version__ + ".post1")
    assert job_hash(job) != digest


def test_batch_file_errors_name_the_entry(tmp_path, capsys):
    bad = tmp_path / "b.toml"
    bad.write_text('[[take]]\ninput = "x.mp4"\nhaed = "fiducial"\n')
    assert main(["batch", str(bad)]) == 2
    assert "take[0] has unknown key(s) ['haed']" in capsys.readouterr().err
    bad.write_text('[[take]]\ninput = ""\n')                  # was a TypeError from glob
    assert main(["batch", str(bad)]) == 2
    assert "take[0].input is empty" in capsys.readouterr().err


def test_dask_cluster_gives_the_local_results_and_survives_a_lost_worker(tmp_path):
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    import pytest

    pytest.importorskip("dask.distributed")
    shots = tmp_path / "shots"
    shots.mkdir()
    for k in range(6):
        n = 1500 + 100 * k
        write_video(shots / f"long{k}.mp4", (index_image(i) for i in range(n)), np.arange(n) / 30.0)
    toml = tmp_path / "batch.toml"
    toml.write_text('[defaults]\noutput_dir = "local"\n\n[[take]]\ninput = "shots/*.mp4"\n')
    local = {r["name"]: r for r in run_batch(load_batch(toml), workers=2)}
    toml.write_text('[defaults]\noutput_dir = "cluster"\n\n[[take]]\ninput = "shots/*.mp4"\n')

    dask = [os.path.join(os.path.dirname(sys.executable), "dask")]
    if not os.path.exists(dask[0]):
        pytest.skip("the dask command is not installed beside this Python")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                              "--no-dashboard",
                                              "--scheduler-file", str(sched_file)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen(dask + ["worker", address, "--nthreads", "1", "--no-nanny",
                                                  "--no-dashboard", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        victim = procs[1]

        class KillOnFirstReport:
            """The progress stream: when the first take reports, one worker dies mid-batch."""

            def write(self, text):
                if victim.poll() is None:
                    victim.send_signal(signal.SIGKILL)

            def flush(self):
                pass

        cluster = {r["name"]: r
                   for r in run_batch(load_batch(toml), scheduler=address, stream=KillOnFirstReport())}
        assert victim.poll() is not None                      # a worker really was lost
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    assert sorted(cluster) == sorted(local) and all(not r["error"] for r in cluster.values())
    for name in local:
        a = load_take(tmp_path / "local" / f"{name}.json")
        b = load_take(tmp_path / "cluster" / f"{name}.json")
        np.testing.assert_array_equal(a.time_s, b.time_s)
        assert a.source == b.source


def test_one_long_take_split_across_workers_matches_a_single_run(tmp_path):
    from pathlib import Path

    from synth_face_markers import render_face_markers
    from mocap2anim.markers.layout import load_layout

    root = Path(__file__).resolve().parents[1]
    layout_path = root / "examples" / "layouts" / "seed_11_markers.json"
    clip = render_face_markers(load_layout(layout_path), "uv", 400, static=True, seed=4)
    write_video(tmp_path / "long.mp4", clip.frames, fps=30, crf=12)
    base = f'input = "long.mp4"\nface_markers = "{layout_path}"\n'
    (tmp_path / "single.toml").write_text(f'[defaults]\noutput_dir = "single"\n\n[[take]]\n{base}')
    (tmp_path / "chunked.toml").write_text(f'[defaults]\noutput_dir = "chunked"\n\n[[take]]\n{base}'
                                           'chunk_frames = 100\nchunk_overlap = 20\n')
    jobs = load_batch(tmp_path / "chunked.toml")
    assert len(jobs) == 4 and jobs[1].frames == (80, 200)
    run_batch(load_batch(tmp_path / "single.toml"), workers=1)
    chunked = run_batch(jobs, workers=2)
    assert [r["name"] for r in chunked] == ["long"] and not chunked[0]["error"]
    a, b = load_take(tmp_path / "single" / "long.json"), load_take(tmp_path / "chunked" / "long.json")
    np.testing.assert_array_equal(a.time_s, b.time_s)                  # every source frame exactly once
    assert b.frame_count == 400 and b.source.frame_count == 400
    assert ((a.markers.visible == b.markers.visible).mean() > 0.99)  # the same frames seen (occlusions aside)
    both = a.markers.visible & b.markers.visible
    assert np.abs(a.markers.xy_px[both] - b.markers.xy_px[both]).max() < 0.5   # the trackers' tolerance
    assert not list((tmp_path / "chunked").glob(".*part*"))             # chunk takes cleaned up


def test_stitched_gaze_has_one_neutral_across_chunks():
    """Each chunk's pupil tracker takes its own gaze neutral from its first frames: stitched as they are,
    the gaze jumps at every chunk border. The overlap puts every chunk on the first one's neutral."""
    from fractions import Fraction

    from mocap2anim.chunks import stitch_takes
    from mocap2anim.take import PupilTracks, SourceInfo, Take

    T, ranges = 300, [(0, 0, 100), (80, 100, 200), (180, 200, 300)]
    t = np.arange(T) / 30.0
    truth = np.stack([20 * np.sin(t), 8 * np.cos(1.3 * t)], axis=1)              # (T, 2) yaw, pitch
    rng = np.random.default_rng(2)
    parts = []
    for k, (a, _, b) in enumerate(ranges):
        n = b - a
        off = np.array([3.0 * k - 2.0, -1.5 * k])                                  # its own neutral
        g = truth[a:b] + off + rng.normal(0, 0.2, (n, 2))
        g[5] = np.nan                                                            # a lost frame
        px = np.full((n, 2), 100.0)
        src = SourceInfo("x.mp4", "video", 64, 64, n, Fraction(30))
        parts.append(Take(src, t[a:b], pupils=PupilTracks(px, px, g, g - 1.0, np.zeros(n, bool))))
    take = stitch_takes(parts, ranges)
    for side in ("gaze_left_deg", "gaze_right_deg"):
        g = getattr(take.pupils, side)
        err = g - truth - np.nanmedian((g - truth)[:100], axis=0)               # the first chunk's neutral
        assert np.nanmax(np.abs(err)) < 1.2, np.nanmax(np.abs(err))           # was 3-6 deg off past a border
        steps = np.abs(np.diff(g, axis=0))
        assert np.nanmax(steps[[98, 99, 100, 198, 199, 200]]) < 1.5             # no jump at the borders


def test_stitched_landmark_head_has_one_frame_across_chunks():
    """The landmark tracker's head frame is the camera's at the first face it sees: every chunk has its
    own (a constant rotation on the right). The overlap puts every chunk into the first one's frame."""
    from fractions import Fraction

    from mocap2anim.axes import (euler_seed_from_quat, quat_angle_between, quat_from_euler_seed,
                                 quat_multiply)
    from mocap2anim.chunks import stitch_takes
    from mocap2anim.take import HeadTrack, SourceInfo, Take

    T, ranges = 300, [(0, 0, 100), (80, 100, 200), (180, 200, 300)]
    t = np.arange(T) / 30.0
    truth = quat_from_euler_seed(np.stack([10 * np.sin(t), 25 * np.sin(0.7 * t), 5 * np.cos(t)], axis=1))
    rng = np.random.default_rng(3)
    parts = []
    for k, (a, _, b) in enumerate(ranges):
        n = b - a
        frame = quat_from_euler_seed(np.array([[4.0 * k, -7.0 * k, 3.0 * k]]))       # its own head frame
        q = quat_multiply(truth[a:b], frame)
        q = quat_multiply(q, quat_from_euler_seed(rng.normal(0, 0.2, (n, 3))))     # noise
        valid = np.ones(n, bool)
        valid[7] = False                                                         # a lost frame
        q[~valid] = np.nan
        src = SourceInfo("x.mp4", "video", 64, 64, n, Fraction(30))
        parts.append(Take(src, t[a:b], head=HeadTrack("landmarks", q, euler_seed_from_quat(q), valid)))
    take = stitch_takes(parts, ranges)
    err = np.degrees(quat_angle_between(take.head.quat_wxyz, truth))
    assert np.nanmax(err) < 1.5, np.nanmax(err)                  # was up to 18 deg past a border


def test_stitched_markerless_points_have_one_origin_across_chunks():
    """A markerless chunk follows its feature points' skin from where the landmark model put them in
    its first frame: a few pixels from where the chunk before has them. The overlap puts every chunk's
    points onto the first one's; a marker take's chunks are joined as they are."""
    from fractions import Fraction

    from mocap2anim.chunks import stitch_takes
    from mocap2anim.take import MarkerTracks, SourceInfo, Take

    T, ranges = 300, [(0, 0, 100), (80, 100, 200), (180, 200, 300)]
    t = np.arange(T) / 30.0
    names = ("4.1", "8.3", "2.1")
    truth = np.stack([np.stack([200 + 30 * np.sin(t + i), 150 + 10 * np.cos(0.5 * t + i)], axis=1)
                      for i in range(3)], axis=1)                                  # (T, 3, 2)
    rng = np.random.default_rng(5)

    def parts(landmarks: bool):
        out = []
        for k, (a, _, b) in enumerate(ranges):
            xy = truth[a:b] + rng.normal(0, 2.0, (1, 3, 2)) * (k > 0) + rng.normal(0, 0.05, (b - a, 3, 2))
            vis = np.ones((b - a, 3), bool)
            vis[5, 1] = False                                                          # a lost point
            xy[~vis] = np.nan
            src = SourceInfo("x.mp4", "video", 640, 480, b - a, Fraction(30))
            out.append(Take(src, t[a:b], markers=MarkerTracks(names, xy, vis, camera="static"),
                            options={"track": {"landmarks": landmarks}}))
        return out

    err = np.linalg.norm(stitch_takes(parts(True), ranges).markers.xy_px - truth, axis=2)
    assert np.nanmax(err) < 0.3, np.nanmax(err)                    # 2 px offsets past each border before
    marker_take = parts(False)
    joined = stitch_takes(marker_take, ranges).markers.xy_px
    assert np.array_equal(joined[100:200], marker_take[1].markers.xy_px[20:], equal_nan=True)
