"""FlyNeRF: NeRF-based aerial mapping that sends the drone back where its reconstruction is weak."""

__version__ = "0.1.0"
