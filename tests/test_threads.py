"""The native libraries' thread pools while tracking (mocap2anim/threads.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from mocap2anim.frames import write_video
from mocap2anim.track import TrackOptions, track

threadpoolctl = pytest.importorskip("threadpoolctl")


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_track_runs_blas_on_one_thread_and_gives_the_threads_back(tmp_path):
    import scipy.linalg  # noqa: F401  (SciPy's own OpenBLAS, as the trackers load it)

    video = write_video(tmp_path / "v.mp4", [np.full((48, 64, 3), 90, np.uint8)] * 3, fps=30)
    before = _blas_threads()
    if max(before) == 1:
        pytest.skip("BLAS runs on one thread here anyway (one core)")
    during: list[list[int]] = []
    track(str(video), TrackOptions(pupils=True), progress=False,
          on_frame=lambda i: during.append(_blas_threads()))
    assert len(during) == 3 and all(t and max(t) == 1 for t in during), during
    assert _blas_threads() == before


def test_a_batch_worker_keeps_to_its_share_of_the_cores():
    code = ("import cv2, threadpoolctl; from mocap2anim.threads import share_cores; share_cores(2); "
            "print(cv2.getNumThreads(), max(i['num_threads'] for i in threadpoolctl.threadpool_info()"
            " if i['user_api'] == 'blas'))")
    out = subprocess.run([sys.executable, "-c", "import numpy, scipy.linalg; " + code], capture_output=True,
                         text=True, check=True).stdout.split()
    assert [int(v) for v in out] == [max(1, (os.cpu_count() or 1) // 2), 1]
