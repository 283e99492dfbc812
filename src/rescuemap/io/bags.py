"""ROS bags in and out, with no ROS installation (PyPI ``rosbags``): Range readings and tf, mapped or recorded.

This module is the one place to import from; the work is done in one module per concept:

* :mod:`.bag_read` -- :func:`read_bag`: ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or MCAP storage)
  through ``rosbags.highlevel.AnyReader``; every ``sensor_msgs/Range`` topic as columns (:class:`RangeStream`),
  ``/tf`` and ``/tf_static`` in a :class:`~rescuemap.io.tfbuffer.TfBuffer`.
* :mod:`.bag_decode` -- Range and TFMessage bytes decoded without a Python call per field, rosbags' generic
  decoder for whatever has another layout.
* :mod:`.bag_map` -- :func:`map_bag`: each Range reading fused as a cone (``ULTRASOUND``) or a line
  (``INFRARED``) at the pose tf gives at its stamp, and :class:`MapBagReport` (what was fused, what was skipped
  and why: :data:`SKIP_REASONS`).
* :mod:`.bag_write` -- :func:`open_bag` (a bag written atomically) and :func:`write_readings_bag` (readings as
  Range + tf, the robot's tf tree of SPEC section 1).
"""

from __future__ import annotations

from .bag_decode import INFRARED, RANGE_TYPE, TF_TYPES, ULTRASOUND
from .bag_decode import _decode_ranges as _decode_ranges  # the tests check the private decoders against rosbags
from .bag_decode import _decode_tf_messages as _decode_tf_messages
from .bag_decode import _Decoder as _Decoder
from .bag_map import (
    ERROR_FRACTION,
    SKIP_REASONS,
    VARIANCE_SIGMAS,
    MapBagReport,
    TopicReport,
    bag_sensor_spec,
    map_bag,
    recorded_spec,
)
from .bag_read import BagContents, RangeStream, read_bag
from .bag_write import BagWriter, Storage, as_recorded, open_bag, write_readings_bag
from .bag_write import _typestore as _typestore

__all__ = [
    "ERROR_FRACTION",
    "INFRARED",
    "RANGE_TYPE",
    "SKIP_REASONS",
    "TF_TYPES",
    "ULTRASOUND",
    "VARIANCE_SIGMAS",
    "BagContents",
    "BagWriter",
    "MapBagReport",
    "RangeStream",
    "Storage",
    "TopicReport",
    "as_recorded",
    "bag_sensor_spec",
    "map_bag",
    "open_bag",
    "read_bag",
    "recorded_spec",
    "write_readings_bag",
]
