"""Rigid-body geometry: the PTZ chain and poses (:mod:`.frames`), voxel keys of the grid (:mod:`.grid`)."""
