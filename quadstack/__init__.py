"""quadstack: the command line and the lockstep SITL runner that wires `sim` to `flightstack`."""
