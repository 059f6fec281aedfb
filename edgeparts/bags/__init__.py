"""The recording contract over ROS bags: read and write stereo recordings of grasp trials.

A recording (ROS 1 ``.bag``, ROS 2 ``.mcap`` / ``.db3`` or a ROS 2 bag directory) holds a
stereo pair of image topics with their camera_info, ``/tf`` and ``/tf_static``, joint states
and one grasp outcome per trial; topic and frame names come from a :class:`RecordingConfig`.
The contract (topics, types, frames, the ``GraspOutcome`` message, trial semantics) is
described in ``docs/recording.md``.

Read with :func:`open_recording` (a :class:`Recording`; :func:`check_recording` checks a path
before, :func:`is_recording` tells one from other files), write with
:class:`RecordingWriter`; :class:`TfBuffer` composes and interpolates tf trees. The message
types a bag does not define (ROS 2 bags recorded before Iron define none) are read with a
typestore, one of :data:`TYPESTORES`: ROS 1 Noetic or ROS 2 Humble unless named
(``open_recording(..., typestore="ros2_foxy")`` or ``RecordingConfig.typestore``).

A file the bag library cannot read is a one-line ``FileFormatError`` naming it and where it
broke; single damaged messages (unreadable, damaged images, listed by the index but lost)
are skipped and counted per topic: ``Recording.damaged``, ``Recording.check_damage``
(``docs/recording.md``, "Damaged recordings").
"""

from __future__ import annotations

# The modules: contract <- decode, tf, values <- summary <- reader (with pairing) and
# contract, decode <- writer; this package's __init__ is the API.
from edgeparts.bags.contract import (
    GRASP_OUTCOME_MSG_ROS1,
    GRASP_OUTCOME_MSG_ROS2,
    GRASP_OUTCOME_TYPE,
    TYPESTORES,
    RecordingConfig,
    Storage,
    Trial,
    make_typestore,
    parse_typestore,
    ros_quaternion_from_wxyz,
    wxyz_from_ros_quaternion,
)
from edgeparts.bags.decode import IMAGE_ENCODINGS, camera_info_from_msg, decode_image
from edgeparts.bags.reader import Recording, check_recording, is_recording, open_recording
from edgeparts.bags.tf import TfBuffer
from edgeparts.bags.values import JointStates, RecordingSummary, StereoPair, TopicSummary
from edgeparts.bags.writer import RecordingWriter

__all__ = [
    "GRASP_OUTCOME_MSG_ROS1",
    "GRASP_OUTCOME_MSG_ROS2",
    "GRASP_OUTCOME_TYPE",
    "IMAGE_ENCODINGS",
    "TYPESTORES",
    "JointStates",
    "Recording",
    "RecordingConfig",
    "RecordingSummary",
    "RecordingWriter",
    "StereoPair",
    "Storage",
    "TfBuffer",
    "TopicSummary",
    "Trial",
    "camera_info_from_msg",
    "check_recording",
    "decode_image",
    "is_recording",
    "make_typestore",
    "open_recording",
    "parse_typestore",
    "ros_quaternion_from_wxyz",
    "wxyz_from_ros_quaternion",
]
