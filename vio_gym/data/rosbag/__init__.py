"""ROS bag sources (``bag:PATH``) through rosbags: ROS 1 and ROS 2, raw and compressed images."""

from vio_gym.data.rosbag.source import BagSequence, open_sequence, read_sidecar, sidecar_path
from vio_gym.data.rosbag.topics import PRESETS, TopicMap, propose_topic_map

__all__ = ["BagSequence", "open_sequence", "TopicMap", "PRESETS", "propose_topic_map", "read_sidecar", "sidecar_path"]
