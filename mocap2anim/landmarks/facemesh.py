"""MediaPipe FaceMesh (the legacy ``solutions.face_mesh``), whose weights ship inside the ``mediapipe``
wheel: nothing is downloaded at run time. The only module that imports ``mediapipe``; installed with
``pip install 'mocap2anim[landmarks]'``.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager

import numpy as np

from ..errors import NotAvailableError
from .table import MESH_POINTS

__all__ = ["FaceMesh", "INSTALL_HINT", "check_installed", "quiet_descriptor"]

INSTALL_HINT = "markerless tracking needs the landmarks extra: pip install 'mocap2anim[landmarks]'"


def check_installed() -> None:
    """Raise :class:`NotAvailableError` (with the install line) unless ``mediapipe`` can be imported;
    cheap (nothing is imported)."""
    import importlib.util

    if importlib.util.find_spec("mediapipe") is None:
        raise NotAvailableError(INSTALL_HINT)


@contextmanager
def quiet_descriptor(fd: int = 2):
    """Point the process's file descriptor ``fd`` (default stderr) at /dev/null meanwhile, so that what
    native code writes there is dropped. The library's C++ logs its set-up on stderr (TensorFlow Lite,
    absl: a dozen lines a run, of no use to a user) when it is loaded, when the graph is made and when
    it first finds a face; its errors reach Python as exceptions."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _solutions():
    try:
        with quiet_descriptor():
            from mediapipe.python.solutions import face_mesh
    except ImportError:
        raise NotAvailableError(INSTALL_HINT) from None
    return face_mesh


class FaceMesh:
    """478 face landmarks per picture (468 mesh points and the two irises' five each).

    Parameters
    ----------
    video : bool
        Frames of one video: the model follows the face from the last frame's landmarks and runs its
        face detector only when it loses it (faster and steadier); else every picture on its own.
    min_confidence : float
        Face detection (and, for video, tracking) confidence below which no face is reported.

    Raises
    ------
    NotAvailableError
        ``mediapipe`` is not installed.
    """

    def __init__(self, video: bool = True, min_confidence: float = 0.5):
        face_mesh = _solutions()
        with quiet_descriptor():
            self._model = face_mesh.FaceMesh(static_image_mode=not video, max_num_faces=1,
                                             refine_landmarks=True, min_detection_confidence=min_confidence,
                                             min_tracking_confidence=min_confidence)
            self._model.process(np.zeros((64, 64, 3), np.uint8))     # starts the graph's threads
            time.sleep(0.1)
        self._started = False

    def __call__(self, rgb: np.ndarray) -> np.ndarray | None:
        """Landmarks of the most prominent face.

        Parameters
        ----------
        rgb : (H, W, 3) uint8 array
            The picture in RGB order.

        Returns
        -------
        (478, 3) float array or None
            x, y in pixels (x right, y down, the centre of the top-left pixel at 0) and z, the model's
            relative depth in pixels of the same scale (smaller is nearer the camera; the origin near the
            head's centre); None when no face is found.
        """
        h, w = rgb.shape[:2]
        if self._started:
            result = self._model.process(np.ascontiguousarray(rgb))
        else:
            # The graph sets itself up (and says so, from its own threads, a moment after it answers)
            # on the first picture with a face.
            with quiet_descriptor():
                result = self._model.process(np.ascontiguousarray(rgb))
                self._started = result.multi_face_landmarks is not None
                if self._started:
                    time.sleep(0.2)
        faces = result.multi_face_landmarks
        if not faces:
            return None
        lm = faces[0].landmark
        if len(lm) != MESH_POINTS:
            return None
        out = np.array([(p.x, p.y, p.z) for p in lm], dtype=np.float64)
        # Normalised to the picture's size (0..1 across its edges): pixels, on the centre convention.
        out *= (w, h, w)
        out[:, :2] -= 0.5
        return out

    def close(self) -> None:
        self._model.close()
