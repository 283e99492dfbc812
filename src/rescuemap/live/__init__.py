"""The map as it grows, streamed while the robot scans (``rescuemap live``).

The parts, each a module, take a :class:`~rescuemap.mapping.voxelmap.VoxelMap` and the robot's frames only, so a
simulated scan and a real robot (the ``foxglove_bridge`` client) feed the same ones:

* :mod:`.frames`: the robot's transform tree at a stamp (``world -> base_link -> ptz_pan -> ptz_tilt -> sensor``,
  REP 103) and the current beam;
* :mod:`.changes`: which voxels a batch of readings touched, and the occupied set kept up to date from them
  (what changed since the last message, without reading the whole map);
* :mod:`.decay`: stale evidence fading toward the prior with a half-life of stamp time;
* :mod:`.foxglove_sink`: the Foxglove messages (``PointCloud``, ``FrameTransforms``, ``SceneUpdate``, ``Grid``) to
  the SDK's WebSocket server and/or an MCAP file;
* :mod:`.session`: fusing readings as they arrive, throttled publishing, periodic atomic saves, latency figures;
* :mod:`.simulated`: the simulator's scan, stop by stop, into a session.

Readings arrive one at a time, so a live map fuses each as its cone or line, as it arrives, even for the
default preset, whose batch maps deconvolve a sonar's sweep (:mod:`rescuemap.mapping.presets`): a reading
alone has no neighbours to fit a local plane with, and buffering a standing pose's sweep would hold its
evidence back from the stream until the pose changed. A live map is therefore the batch map of the same
readings without the deconvolution (``rescuemap map-bag --no-deconvolve``); its file records no deconvolution.
``rescuemap map-bag`` of the recording gives the deconvolved map.
"""
