"""Pupils, gaze and blinks (:mod:`.pupils`)."""
