"""How well a take's FAPs follow a rendered performer's known FAPs (``truth.json`` of a clip made by
``tests/render3d.py``): shared by the markerless tests and ``bench/landmarks_budget.py``."""

from __future__ import annotations

import numpy as np


def fap_correlations(take, truth: dict, fps: int = 30) -> dict[str, float]:
    """{FAP name: correlation of the take's animated FAP with the truth's} for every FAP the truth has,
    over the animation frames where the take's FAP is defined (the truth interpolated onto them)."""
    from mocap2anim.animation import animation_from_take

    anim = animation_from_take(take, fps=fps)
    t = np.array(truth["time_s"])
    out = {}
    for name, values in truth["faps"].items():
        v = anim.faps.values[:, anim.faps.names.index(name)]
        ok = np.isfinite(v)
        out[name] = float(np.corrcoef(v[ok], np.interp(anim.grid.times_s, t, values)[ok])[0, 1])
    return out
