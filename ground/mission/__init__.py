"""The two-flight mission: stages, configuration, evaluation in simulation, report."""

from .config import PRESETS, MissionConfig, preset
from .mission import Mission, MissionError

__all__ = ["PRESETS", "MissionConfig", "preset", "Mission", "MissionError"]
