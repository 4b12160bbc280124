"""Sequence sources: the synthetic tunnel, ROS bags, EuRoC folders, the CERBERUS catalog."""

from vio_gym.data.catalog import list_sequences, open_sequence, register_dataset, register_scheme
from vio_gym.data.sequence import Sequence

__all__ = ["Sequence", "open_sequence", "list_sequences", "register_dataset", "register_scheme"]
