"""The constants every package shares, each defined once: simulation time's unit and gravity."""

NS = 1_000_000_000  # nanoseconds per second: simulation time is integer nanoseconds
GRAVITY = 9.81  # m/s^2, |G| of (2.9)
