"""Camera sources behind one interface: synthetic, replayed, simulated, RealSense."""

from .base import CameraSource, CapturedImage, iterate
from .replay import ReplayCamera
from .synthetic import SyntheticCamera, d435i_colour_intrinsics

__all__ = ["CameraSource", "CapturedImage", "iterate", "ReplayCamera", "SyntheticCamera", "d435i_colour_intrinsics"]
