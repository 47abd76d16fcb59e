"""Marker segmentation (:mod:`.segment`), shared by the head-rig and the facial-marker trackers."""
