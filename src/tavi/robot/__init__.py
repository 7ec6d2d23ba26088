"""The simulated robot: Allegro hand kinematics, tactile pads and the MJCF model builder."""

from .allegro import JOINT_HIGH, JOINT_LOW, JOINT_NAMES, NUM_HAND_JOINTS, fingertip_positions
from .model import PALM_DOWN_QUAT, ArmConfig, HandConfig, hand_mjcf
from .tactile import NUM_PADS, PAD_NAMES, TACTILE_SHAPE, read_tactile

__all__ = [
    "JOINT_HIGH",
    "JOINT_LOW",
    "JOINT_NAMES",
    "NUM_HAND_JOINTS",
    "NUM_PADS",
    "PAD_NAMES",
    "PALM_DOWN_QUAT",
    "TACTILE_SHAPE",
    "ArmConfig",
    "HandConfig",
    "fingertip_positions",
    "hand_mjcf",
    "read_tactile",
]
