"""Ingest: frames from the drones -> nerfstudio-format datasets on disk."""

from .dataset import FlightDataset, write_merged
from .service import Ingest, IngestStats

__all__ = ["FlightDataset", "Ingest", "IngestStats", "write_merged"]
