"""The ground station's link with MAVLink 2 signing, against an in-process SITL vehicle on real loopback
sockets: it gives the vehicle a key (SETUP_SIGNING), signs from then on and its parameter sets are
confirmed and the vehicle's frames verify with the key; a link without the key is refused; the link turns
signing off again."""

import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.signing import frame_signature, key_from_passphrase
from groundstation.link import GroundLink
from quadstack.bench.harness import free_base_port
from quadstack.sitl import Sitl

KEY = key_from_passphrase("ground station")
NOW_PER_STEP = 0.01  # the ground station's clock follows simulated time



def test_link_sets_up_signing_signs_its_sets_and_turns_signing_off(tmp_path):
    link = GroundLink(("127.0.0.1", 0))
    heard = []  # the stranger's STATUSTEXT lines
    stranger = GroundLink(("127.0.0.1", 0), on_status=lambda sid, line: heard.append(line.text))  # no key
    sitl = Sitl(1, speed=0.0, gcs=[f"udp:127.0.0.1:{link.address[1]}"], base_port=free_base_port(1), data_dir=tmp_path)
    clock = {"t": 0.0}

    def run(seconds: float):
        for _ in range(int(seconds * 100)):
            sitl.step()
            clock["t"] += NOW_PER_STEP
            link.poll(clock["t"])
            stranger.poll(clock["t"])

    try:
        run(0.5)
        signing = sitl.vehicles[0].endpoint.signing
        registry = sitl.vehicles[0].vehicle.stack.params
        link.setup_signing(1, KEY)
        run(0.1)
        assert signing.on and signing.signer.key == KEY and link.mav.signing.secret_key == KEY

        results = []
        link.vehicles[1].params.set("BS_POS_A1", 0.8, clock["t"], lambda ok, why: results.append(ok))
        run(0.1)
        assert results == [True] and registry["BS_POS_A1"] == pytest.approx(0.8)
        assert link.mav.signing.goodsig_count > 20 and link.mav.signing.badsig_count == 0  # the vehicle signs

        stranger.vehicle(1).state.address = sitl.vehicles[0].link.address
        refused = []
        stranger.vehicles[1].params.set("BS_POS_A1", 0.6, clock["t"], lambda ok, why: refused.append(ok))
        run(3.0)
        assert True not in refused and registry["BS_POS_A1"] == pytest.approx(0.8)
        assert signing.refused_by_reason["unsigned"] >= 1
        assert any(text.startswith("unsigned PARAM_SET from 255/190 refused") for text in heard), heard

        link.setup_signing(1, None)
        run(0.1)
        assert not signing.on
        sent = link.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(link.mav)
        assert frame_signature(sent) is None
    finally:
        sitl.close()
        link.close()
        stranger.close()
