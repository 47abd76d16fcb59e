"""Which face-mesh landmark is which MPEG-4 feature point (numpy-free tables).

The landmarks are MediaPipe FaceMesh's 478 (468 mesh points and, with ``refine_landmarks``, 5 per
iris: 468 the centre of the subject's right iris, 473 of the left). "Left" and "right" are the
subject's own, as in MPEG-4: the subject's left is the image's right in a frontal, non-mirrored view.

A feature point is one landmark or the mean of a few (an eyebrow's end lies between the mesh's upper
and lower brow contours). The table is documented in ``docs/landmarks.md``; the FDP names are those of
ISO/IEC 14496-2 Annex C (e.g. 4.1 "right corner of left eyebrow" is the inner end of the left brow;
3.7 "left corner of left eye" its outer corner).
"""

from __future__ import annotations

__all__ = ["FDP_FROM_MESH", "RIGID_MESH", "ORIGIN_MESH", "EYE_CORNERS", "EYELIDS", "IRIS_CENTRES",
           "MESH_POINTS"]

#: FDP id -> mesh landmark indices (their mean is the point).
FDP_FROM_MESH: dict[str, tuple[int, ...]] = {
    # chin, inner lips
    "2.1": (152,),          # bottom of the chin
    "2.2": (13,),           # middle of the inner upper lip contour
    "2.3": (14,),           # middle of the inner lower lip contour
    "2.4": (308,),          # left corner of the inner lip contour
    "2.5": (78,),           # right corner of the inner lip contour
    "2.6": (311,),          # inner upper lip, midway between 2.2 and 2.4
    "2.7": (81,),           # inner upper lip, midway between 2.2 and 2.5
    "2.8": (402,),          # inner lower lip, midway between 2.3 and 2.4
    "2.9": (178,),          # inner lower lip, midway between 2.3 and 2.5
    # eyes
    "3.1": (386,),          # centre of the upper left eyelid
    "3.2": (159,),          # centre of the upper right eyelid
    "3.3": (374,),          # centre of the lower left eyelid
    "3.4": (145,),          # centre of the lower right eyelid
    "3.5": (473,),          # centre of the left pupil (iris centre)
    "3.6": (468,),          # centre of the right pupil
    "3.7": (263,),          # left corner of the left eye (outer)
    "3.8": (133,),          # left corner of the right eye (inner)
    "3.11": (362,),         # right corner of the left eye (inner)
    "3.12": (33,),          # right corner of the right eye (outer)
    # eyebrows
    "4.1": (336, 285),      # inner end of the left brow
    "4.2": (107, 55),       # inner end of the right brow
    "4.3": (334,),          # top of the left brow
    "4.4": (105,),          # top of the right brow
    "4.5": (300, 276),      # outer end of the left brow
    "4.6": (70, 46),        # outer end of the right brow
    # cheek bones
    "5.3": (280,),
    "5.4": (50,),
    # outer lips
    "8.1": (0,),            # middle of the outer upper lip contour
    "8.2": (17,),           # middle of the outer lower lip contour
    "8.3": (291,),          # left corner of the outer lip contour
    "8.4": (61,),           # right corner of the outer lip contour
    "8.5": (269,),          # outer upper lip, midway between 8.1 and 8.3
    "8.6": (39,),           # outer upper lip, midway between 8.1 and 8.4
    "8.7": (405,),          # outer lower lip, midway between 8.2 and 8.3
    "8.8": (181,),          # outer lower lip, midway between 8.2 and 8.4
    "8.9": (37,),           # right peak of the Cupid's bow
    "8.10": (267,),         # left peak of the Cupid's bow
    # nose
    "9.1": (327,),          # left nostril border
    "9.2": (98,),           # right nostril border
    "9.3": (1,),            # nose tip
    "9.12": (197,),         # lower end of the nose bone (bridge)
    "9.15": (2,),           # bottom middle of the nose
    # hairline
    "11.1": (10,),          # top of the forehead, middle
}

#: Landmarks on rigid parts of the face (forehead, nose bridge and tip, eye corners, upper temples): the
#: head pose is fitted to these; expressions barely move them. Not the face's outline at the cheeks
#: (127, 356, 234, 454): the model puts those on the silhouette, which moves over the head as it turns
#: (on the rendered performer: head 2.1 -> 1.7 deg median, open_jaw's correlation 0.64 -> 0.73).
RIGID_MESH: tuple[int, ...] = (
    10, 151, 9, 8, 168, 6, 197, 195, 5, 4, 1, 2, 98, 327,           # the face's midline and nostrils
    109, 338, 67, 297, 103, 332, 54, 284, 21, 251,                   # forehead
    162, 389,                                                        # upper temples
    33, 133, 362, 263,                                               # eye corners
)

#: The head's origin is the centroid of these: the rigid landmarks and the cheeks' outline. It sets
#: the depth at which :func:`mocap2anim.gaze.gaze_from_pose` carries the eyeballs, which the cheeks
#: bring near the eyeballs' centres (the exported gaze of the rendered performer: 3.1 deg median, 4.3
#: with the origin among the rigid landmarks alone, in front of the eyes).
ORIGIN_MESH: tuple[int, ...] = RIGID_MESH + (127, 356, 234, 454)

#: (outer, inner) eye corners per eye, the subject's left then right.
EYE_CORNERS: tuple[tuple[int, int], tuple[int, int]] = ((263, 362), (33, 133))
#: (upper, lower) eyelid centres per eye, the subject's left then right.
EYELIDS: tuple[tuple[int, int], tuple[int, int]] = ((386, 374), (159, 145))
#: Iris centres, the subject's left then right.
IRIS_CENTRES: tuple[int, int] = (473, 468)
#: Landmarks the model gives (mesh and irises).
MESH_POINTS = 478
