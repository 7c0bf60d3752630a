"""The Vehicles tab's Signing folder without a browser (the app harness of test_app_panels: two in-process
SITL vehicles over loopback MAVLink): give the selected vehicle a key, the station signs and its parameter
edits still reach both vehicles (the other one does not sign and takes anything), then turn it off."""

import pytest

from groundstation.signing_panel import key_of


def test_signing_panel_sets_up_the_selected_vehicle_and_turns_it_off(gs):
    panel = gs.app.signing
    panel.set_up()
    assert panel.status.content == "enter a passphrase first"
    panel.passphrase.value = "formation"
    panel.set_up()
    gs.run(0.2)
    gs.app.refresh_panels()
    assert gs.vehicle(1).endpoint.signing.signer.key == key_of("formation")
    assert not gs.vehicle(2).endpoint.signing.on
    assert panel.status.content == "this station signs  \nvehicle 1: signing on (key from 255/190)"
    for system_id in (1, 2):
        results = []
        gs.link.vehicles[system_id].params.set("BS_POS_A1", 0.7, gs.t, lambda ok, why: results.append(ok))
        gs.run(0.1)
        assert results == [True] and gs.vehicle(system_id).vehicle.stack.params["BS_POS_A1"] == pytest.approx(0.7)
    panel.turn_off()
    gs.run(0.2)
    gs.app.refresh_panels()
    assert not gs.vehicle(1).endpoint.signing.on
    assert panel.status.content == "this station does not sign  \nvehicle 1: signing off"
