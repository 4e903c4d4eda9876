"""A simulated PX4-like vehicle that the real MAVSDK flies over MAVLink on loopback UDP."""

from .vehicle import PX4_MODES, SimVehicle, VehicleConfig, body2world_from_ned_yaw, config_for_volume

__all__ = ["PX4_MODES", "SimVehicle", "VehicleConfig", "body2world_from_ned_yaw", "config_for_volume"]
