"""Simulated device firmware: IMU-440, Superstar II and KVH C100 state machines over simulated data."""

from firmware_sim.devices.base import Schedule, SimDevice
from firmware_sim.devices.imu440 import Imu440
from firmware_sim.devices.kvh import Kvh
from firmware_sim.devices.superstar2 import Superstar2

__all__ = ["Imu440", "Kvh", "Schedule", "SimDevice", "Superstar2"]
