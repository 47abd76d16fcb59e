"""Markerless faces: a face-landmark model's points as virtual MPEG-4 feature-point markers
(:mod:`.table`), the model itself (:mod:`.facemesh`, the only module that imports it), and the tracker
that turns its points into marker tracks, a head pose and pupils (:mod:`.tracker`)."""
