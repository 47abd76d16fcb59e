"""Curve plots of a take: head rotation, the main FAPs and gaze over time (PNG, through matplotlib)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .atomic import atomic_output
from .mpeg4 import AU_RAD
from .take import Take

__all__ = ["plot_take", "MAIN_FAPS"]

MAIN_FAPS = ("open_jaw", "raise_l_cornerlip_o", "raise_r_cornerlip_o", "stretch_l_cornerlip_o",
             "raise_l_i_eyebrow",
             "raise_r_i_eyebrow", "raise_l_o_eyebrow", "lower_t_midlip_o")  # blinks: grey in the gaze panel


def plot_take(take: Take, out: str | os.PathLike, force: bool = False) -> Path:
    """Write a PNG with one panel per tracked channel group (the FAPs at the source's nominal rate)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .animation import animation_from_take

    panels = []
    if take.head is not None:
        panels.append("head")
    fps = take.source.fps_nominal or 30
    anim = animation_from_take(take, fps if fps.denominator <= 1001 else 30, "fap")
    if anim.faps.names:
        panels.append("faps")
    if take.pupils is not None:
        panels.append("gaze")
    if not panels:
        panels.append("timing")
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.6 * len(panels)), sharex=True, squeeze=False)
    t = take.time_s - take.time_s[0]
    for ax, panel in zip(axes[:, 0], panels):
        if panel == "head":
            assert take.head is not None
            for c, label in enumerate(("alpha (x)", "beta (y)", "gamma (z)")):
                ax.plot(t, take.head.euler_deg[:, c], label=label, lw=1.2)
            ax.set_ylabel("head, deg")
        elif panel == "faps":
            ta = anim.grid.times_s - take.time_s[0]
            for name in MAIN_FAPS:
                if name in anim.faps:
                    ax.plot(ta, anim.faps[name], label=name, lw=1.2)
            ax.set_ylabel("FAP units")
        elif panel == "gaze":
            # The gaze the rig gets (with a head pose: eyeballs carried by it; kept within the human
            # range and conjugate), not the tracker's raw per-frame estimate.
            p = take.pupils
            assert p is not None
            ta = anim.grid.times_s - take.time_s[0]
            deg = lambda name: np.rad2deg(anim.faps[name] * AU_RAD) if name in anim.faps else np.full(len(ta),
                                                                                                      np.nan)
            ax.plot(ta, deg("yaw_l_eyeball"), label="left yaw", lw=1.2)
            ax.plot(ta, deg("pitch_l_eyeball"), label="left pitch", lw=1.2)
            ax.plot(ta, deg("yaw_r_eyeball"), label="right yaw", lw=1, ls="--")
            for k in np.flatnonzero(p.blink):
                ax.axvspan(t[k] - 0.5 / float(fps), t[k] + 0.5 / float(fps), color="0.85", lw=0)
            ax.set_ylabel("gaze, deg (grey: blink)")
        else:
            ax.plot(t[1:], np.diff(take.time_s) * 1000, lw=1)
            ax.set_ylabel("frame interval, ms")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("time, s")
    fig.suptitle(f"{Path(take.source.uri).name}: {take.frame_count} frames, {take.duration_s:.2f} s")
    fig.tight_layout()
    with atomic_output(out, force) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(out)
