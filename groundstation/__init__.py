"""The ground station: the MAVLink link and its clients, vehicle state, the viser app and the replay view."""
