"""Head-pose trackers: a square fiducial (:mod:`.fiducial`) and three coloured markers
(:mod:`.three_point`)."""
