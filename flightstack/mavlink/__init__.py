"""The on-board MAVLink edge: protocol services and the vehicle's UDP endpoint."""
