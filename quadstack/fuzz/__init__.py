"""The fuzzer: hostile datagrams for the vehicle's MAVLink endpoint and the positioning service, the harnesses
that feed them in process (or over UDP) and check the invariants, and the `quadstack fuzz` run."""
