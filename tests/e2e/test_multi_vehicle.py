"""Three vehicles in one `quadstack sitl` process: separate ports, system ids, parameters and arming state."""

import json
import time

from pymavlink.dialects.v20 import common as M
from sitl_helpers import MavSocket

NAN = float("nan")
A1 = {1: 0.75, 2: 1.25, 3: 1.5}  # BS_POS_A1 per vehicle: exact in float32, all differ from the default 0.7


def _poll_all(links: dict, seconds: float):
    """(k, message) from every link for `seconds` of wall time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for k, link in links.items():
            for _addr, msg in link.poll(0.002):
                yield k, msg


def _command(link: MavSocket, system: int, command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    link.send(link.mav.command_long_encode(system, 1, command, 0, *p))
    return link.wait_type("COMMAND_ACK", 15, lambda a: a.command == command)


def test_three_vehicles_are_independent(start_sitl):
    """Vehicle k answers on its own port with system id k only (every datagram on link k, checked one by
    one), the shared --gcs socket hears k from port k; a PARAM_SET through one port changes only that
    vehicle's parameter; arming and taking off vehicle 2 leaves 1 and 3 disarmed and on the ground in every
    HEARTBEAT / EXTENDED_SYS_STATE they send meanwhile; SIGTERM exits with code 0 and writes every vehicle's
    parameter file at exit (the files are removed just before, so the exit path itself must write them)."""
    listener = MavSocket(("127.0.0.1", 9))  # never sends: only the sitl's --gcs target
    sitl = start_sitl(vehicles=3, speed=4.0, gcs_ports=[listener.address[1]])
    ports = {k: sitl.vehicle_port(k) for k in (1, 2, 3)}
    links = {k: MavSocket(("127.0.0.1", ports[k]), heartbeat_period=1.0) for k in (1, 2, 3)}
    try:
        for link in links.values():
            link.keep = True
        for k, link in links.items():
            hb = link.wait_type("HEARTBEAT", 60)
            assert hb is not None, k
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (k, 1)

        heard: dict[int, set] = {}
        end = time.monotonic() + 60
        while len(heard) < 3 and time.monotonic() < end:
            for addr, msg in listener.poll(0.1):
                if msg.get_type() == "HEARTBEAT":
                    heard.setdefault(addr[1], set()).add(msg.get_srcSystem())
        assert heard == {ports[k]: {k} for k in (1, 2, 3)}, (heard, ports)

        for k, link in links.items():
            link.send(link.mav.param_set_encode(k, 1, b"BS_POS_A1", A1[k], M.MAV_PARAM_TYPE_REAL32))
            echo = link.wait_type("PARAM_VALUE", 15, lambda m: m.param_id == "BS_POS_A1")
            assert echo is not None and echo.param_value == A1[k], (k, echo)
        for k, link in links.items():
            link.send(link.mav.param_request_read_encode(k, 1, b"BS_POS_A1", -1))
            value = link.wait_type("PARAM_VALUE", 15, lambda m: m.param_id == "BS_POS_A1")
            assert value is not None and value.param_value == A1[k], (k, value)

        two = links[2]
        assert two.wait_type("SYS_STATUS", 60, lambda s: s.onboard_control_sensors_health
                             & M.MAV_SYS_STATUS_PREARM_CHECK) is not None
        ack = _command(two, 2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = _command(two, 2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

        others = {1: [], 3: []}  # (armed, landed_state) reports of vehicles 1 and 3 during 2's flight
        top, in_air_since = 0.0, None
        for k, msg in _poll_all(links, 120):  # ends on vehicle 2's clock
            kind = msg.get_type()
            if k in others and kind == "HEARTBEAT":
                others[k].append(("armed", bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)))
            elif k in others and kind == "EXTENDED_SYS_STATE":
                others[k].append(("landed", msg.landed_state))
            elif k == 2 and kind == "GLOBAL_POSITION_INT":
                top = max(top, msg.relative_alt / 1000)
                if top > 0.9 and in_air_since is None:
                    in_air_since = msg.time_boot_ms
                if in_air_since is not None and msg.time_boot_ms > in_air_since + 4000:
                    break
        assert top > 0.9, top
        for k, reports in others.items():
            beats = [armed for what, armed in reports if what == "armed"]
            landed = {state for what, state in reports if what == "landed"}
            assert len(beats) >= 3 and not any(beats), (k, reports)
            assert landed == {M.MAV_LANDED_STATE_ON_GROUND}, (k, landed)
        print(f"\nvehicle 2 up to {top:.2f} m; reports from 1 / 3 meanwhile: {len(others[1])} / {len(others[3])}; "
              f"datagrams checked per link: {[len(link.received) for link in links.values()]}")
        hb2 = two.wait_type("HEARTBEAT", 15)
        assert hb2.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

        for k, link in links.items():
            wrong = [(addr, m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for addr, m in link.received
                     if addr != ("127.0.0.1", ports[k]) or (m.get_srcSystem(), m.get_srcComponent()) != (k, 1)]
            assert len(link.received) > 100 and not wrong, (k, len(link.received), wrong[:5])
    finally:
        for link in links.values():
            link.close()
        listener.close()

    files = {k: sitl.data_dir / "params" / f"vehicle-{k}.json" for k in (1, 2, 3)}
    for path in files.values():
        assert path.exists()  # written on the change already
        path.unlink()
    code, log = sitl.stop()
    assert code == 0 and "parameters saved" in log, log
    for k, path in files.items():
        assert json.loads(path.read_text())["BS_POS_A1"] == A1[k], k
