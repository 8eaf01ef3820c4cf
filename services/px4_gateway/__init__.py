"""PX4 gateway: the one MAVLink link to the flight controller, and its pure helpers (modes, masks, limits)."""
