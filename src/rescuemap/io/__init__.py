"""Map files other tools open: PLY here; PCD, OctoMap ``.bt`` and ROS bags beside it."""
