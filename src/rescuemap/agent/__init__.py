"""The robotic agent: the PTZ raster and the main loop over a simulator (:mod:`.scan`), and a recorded bag standing
in for the simulator (:mod:`.replay`)."""
