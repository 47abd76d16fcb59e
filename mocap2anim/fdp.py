"""MPEG-4 facial feature points (FDPs) by name: the ids trackers and layouts use (no FAP arithmetic here,
so naming a point needs nothing of :mod:`mocap2anim.mpeg4`)."""

from __future__ import annotations

__all__ = ["FDP_GROUPS", "FDP_IDS", "RIGID_FDPS", "LANDMARK_RIGID_FDPS"]

#: Feature point groups and their sizes (84 FDPs in all).
FDP_GROUPS = {
    2: ("chin, jaw, inner lips", 14), 3: ("eyes", 14), 4: ("eyebrows", 6), 5: ("cheeks", 4),
    6: ("tongue", 4), 7: ("head rotation centre", 1), 8: ("outer lips", 10), 9: ("nose", 15),
    10: ("ears", 10), 11: ("hairline", 6),
}
FDP_IDS = tuple(f"{g}.{i}" for g, (_, n) in FDP_GROUPS.items() for i in range(1, n + 1))

#: Feature points on rigid parts of the face (nose bridge and tip, ears, hairline): they move with the
#: head, not with expressions, so they serve to remove head motion.
RIGID_FDPS = ("9.1", "9.2", "9.3", "9.4", "9.5", "9.12", "9.15", "10.1", "10.2", "10.9", "10.10",
              "11.1", "11.2", "11.3")

#: The rigid points of a markerless take (``track --landmarks``): the eye corners and nostrils, which
#: the landmark tracker follows by their skin (:mod:`mocap2anim.landmarks.skin`). The model's own nose
#: tip, bridge and hairline points are not among them: they move with the model's reading of the whole
#: face (on the rendered performer its nose moved 2 px between a still head's first frames), and what
#: they carry into every point is that reading, not the skin's motion.
LANDMARK_RIGID_FDPS = ("3.7", "3.8", "3.11", "3.12", "9.1", "9.2")
