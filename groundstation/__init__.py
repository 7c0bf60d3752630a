"""The ground station: MAVLink link and vehicle state (here), the viser app (next)."""
