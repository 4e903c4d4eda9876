"""The two-flight mission: stages, configuration, artifacts, report."""

from .config import PRESETS, MissionConfig, place, preset
from .mission import Mission, MissionError, MissionExtension, MissionStopped
from .report import ReportSection

__all__ = ["PRESETS", "MissionConfig", "place", "preset", "Mission", "MissionError", "MissionExtension",
           "MissionStopped", "ReportSection"]
