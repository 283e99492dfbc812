"""The mapping core, in the order a reading flows through it.

:mod:`.sensors` (what a sensor is, REP 117 classification) -> :mod:`.readings` (a batch of readings and poses)
-> :mod:`.beams` (readings checked and made ready for the kernels, with each sensor's inverse model of
:mod:`.models`) -> :mod:`.sensor_model` (a beam's cone or line of voxels and their occupancy) -> :mod:`.fusion`
(how a voxel's value is updated) -> :mod:`.store` (the sparse bricks that hold the values) -> :mod:`.voxelmap`
(the map: insert, query, save, load), with :mod:`.mapfile` (the map's native file format) beside it. It never
imports the simulator or the true geometry: it works the same on a real robot's bag.
"""
