"""ROS bags in and out, with no ROS installation (PyPI ``rosbags``): Range readings and tf, read or recorded.

This module is the one place to import from; the work is done in one module per concept:

* :mod:`.read` -- :func:`read_bag`: ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or MCAP storage)
  through ``rosbags.highlevel.AnyReader``; every ``sensor_msgs/Range`` topic as columns (:class:`RangeStream`),
  ``/tf`` and ``/tf_static`` in a :class:`~rescuemap.io.bags.tf.TfBuffer`.
* :mod:`.decode` -- Range and TFMessage bytes decoded without a Python call per field, rosbags' generic
  decoder for whatever has another layout.
* :mod:`.tf` -- :class:`TfBuffer`: the tf tree over time, as tf2 looks transforms up.

Fusing a bag's readings into a map is the agent's work: :func:`rescuemap.agent.replay.map_bag`.
* :mod:`.write` -- :func:`open_bag` (a bag written atomically) and :func:`write_readings_bag` (readings as
  Range + tf, the robot's tf tree of SPEC section 1).
"""

from __future__ import annotations

from .decode import INFRARED, RANGE_TYPE, TF_TYPES, ULTRASOUND
from .decode import _decode_ranges as _decode_ranges  # the tests check the private decoders against rosbags
from .decode import _decode_tf_messages as _decode_tf_messages
from .decode import _Decoder as _Decoder
from .read import BagContents, RangeStream, read_bag
from .tf import TfBuffer
from .write import BagWriter, Storage, as_recorded, open_bag, write_readings_bag
from .write import _typestore as _typestore

__all__ = [
    "INFRARED",
    "RANGE_TYPE",
    "TF_TYPES",
    "ULTRASOUND",
    "BagContents",
    "BagWriter",
    "RangeStream",
    "Storage",
    "TfBuffer",
    "as_recorded",
    "open_bag",
    "read_bag",
    "write_readings_bag",
]
