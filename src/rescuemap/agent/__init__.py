"""The robotic agent, one module per concept:

* :mod:`.scan` -- the raster it runs (:class:`~.scan.ScanConfig`, :func:`~.scan.raster`), the main loop over a
  simulator or a robot (:func:`~.scan.run_scan`) and what it records (:class:`~.scan.Scan`);
* :mod:`.scanfile` -- the scan's file format, named and versioned;
* :mod:`.build` -- maps built from a scan (:func:`~.build.build_map`);
* :mod:`.drive` -- driving between positions by wheel commands;
* :mod:`.replay` -- a recorded bag standing in for the simulator (:func:`~.replay.map_bag`).

The agent talks to :mod:`rescuemap.sim.protocol` only, so it imports without MuJoCo.
"""
