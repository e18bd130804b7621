"""SAE J1939 on CAN (python-can messages, cantools with ``navhil.dbc``): the gateway's navigation output
(VP1, VDS, ARI, ACCS) and the J1939 inputs it reads (IMUs, slope sensors, wheel speed). See
docs/devices.md#sae-j1939 and docs/architecture.md#can."""

from drivers.j1939.codec import DB, DBC_PATH, Decoder, encode, imu_messages, solution_messages

__all__ = ["DB", "DBC_PATH", "Decoder", "encode", "imu_messages", "solution_messages"]
