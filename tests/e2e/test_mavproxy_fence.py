"""MAVProxy's fence module on `quadstack sitl`: it reads SYS_STATUS's geofence bits (present, enabled,
healthy) and says "fence breach" when the healthy bit drops. On the ground, armed, taking off and hovering the
vehicle is inside its fence, so MAVProxy must say the fence is present and enabled and never breached; a
vertical limit below the hover height (GF_MAX_VER_DIST) is a breach, and MAVProxy must say so."""

import time

from sitl_helpers import free_udp_port, wait_until
from test_signing_clients import MavProxy

QUIET_S = 10.0  # wall seconds after MAVProxy found the vehicle, all in its fence, without a fence warning
FENCE_WARNINGS = ("fence breach", "fence disabled", "fence removed")


def _after(lines: list[str], first: str, then: str) -> bool:
    """Whether a line with `then` follows the first line with `first`."""
    starts = [k for k, line in enumerate(lines) if first in line]
    return bool(starts) and any(then in line for line in lines[starts[0] + 1:])


def _warnings(lines: list[str]) -> list[str]:
    return [line for line in lines if any(w in line.lower() for w in FENCE_WARNINGS)]


def test_mavproxy_sees_the_fence_healthy_on_the_ground_and_hovering_and_a_breach_when_there_is_one(start_sitl,
                                                                                                  tmp_path):
    """MAVProxy connects, arms (`arm throttle`), takes off to 1.5 m (`takeoff 1.5`) and the vehicle holds
    there, at least QUIET_S after MAVProxy found it: "fence present" and "fence enabled", no fence warning.
    Then `param set GF_MAX_VER_DIST 0.5`: "fence breach"."""
    port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[port])
    proxy = MavProxy(port, tmp_path)

    def armed() -> bool:
        return any(line.strip() == "ARMED" for line in proxy.lines)
    try:
        proxy.wait_for("Detected vehicle 1:1")
        found = time.monotonic()
        proxy.wait_for("fence enabled")
        proxy.command("param fetch")
        proxy.wait_for("Received ")
        end = time.monotonic() + 60  # arming waits for the estimator to settle after start
        while not armed():
            assert time.monotonic() < end, "".join(proxy.lines)
            proxy.command("arm throttle")
            try:
                wait_until(armed, 5)
            except TimeoutError:
                pass
        proxy.command("takeoff 1.5")
        wait_until(lambda: _after(proxy.lines, "Mode TAKEOFF", "Mode LOITER"), 60, what="the take-off, then HOLD")
        wait_until(lambda: time.monotonic() - found >= QUIET_S, QUIET_S + 1)
        quiet = list(proxy.lines)
        proxy.command("param set GF_MAX_VER_DIST 0.5")
        proxy.wait_for("fence breach", 30)
    finally:
        proxy.close()
    out = "".join(quiet)
    assert "fence present" in out and "fence enabled" in out, out
    assert _warnings(quiet) == [], out
    assert sitl.stop()[0] == 0
