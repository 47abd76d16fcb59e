from fractions import Fraction

import numpy as np

from mocap2anim.timestamps import analyse_timestamps


def test_constant_rate_is_clean():
    t = np.arange(300) * Fraction(1001, 30000)
    f = analyse_timestamps(np.array([float(x) for x in t]), Fraction(30000, 1001))
    assert f.clean and not f.vfr and f.gaps == () and f.duplicates == ()
    assert abs(f.median_interval_s - 1001 / 30000) < 1e-12


def test_millisecond_time_base_rounding_is_not_vfr():
    # 29.97 fps stored on a 1 ms time base: intervals of 33 and 34 ms.
    t = np.floor(np.arange(600) * 1001 / 30) / 1000
    assert not analyse_timestamps(t, Fraction(30000, 1001)).vfr


def test_gap_duplicate_and_backwards_are_found():
    t = np.arange(100) / 30.0
    t = np.delete(t, [40, 41, 42])              # three frames dropped before index 40
    t = np.insert(t, 10, t[10])                 # frame 11 duplicates frame 10
    t = np.insert(t, 60, t[59] - 0.01)          # frame 60 goes backwards
    f = analyse_timestamps(t, 30)
    assert f.duplicates == (11,)
    assert f.backwards == (60,)
    assert len(f.gaps) >= 1
    g = f.gaps[0]
    assert g.index == 41 and g.missing_frames == 3
    assert abs(g.end_s - 43 / 30) < 1e-12
    assert "gap" in f.summary() and "duplicated" in f.summary()


def test_variable_rate_is_found():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(1 / 40, 1 / 25, 200))
    f = analyse_timestamps(t, None)
    assert f.vfr and not f.clean


def test_short_inputs():
    assert analyse_timestamps(np.array([]), 30).clean
    assert analyse_timestamps(np.array([0.5]), 30).clean
    f = analyse_timestamps(np.array([0.5, 0.5]), 30)
    assert f.duplicates == (1,)
