"""The parameter registry: MAVLink-valid declarations, validation that keeps refused values out."""

import math

import pytest

from flightstack.params import PARAMETERS, ParamError, ParamRegistry


def test_every_declaration_is_complete_and_mavlink_sized():
    """<= 16 characters, a unit string, a description, default inside [min, max]."""
    names = set()
    for p in PARAMETERS:
        assert 1 <= len(p.name) <= 16
        assert p.name not in names
        names.add(p.name)
        assert p.description and p.kind in (int, float)
        assert p.min <= p.default <= p.max


def test_out_of_range_and_wrong_type_sets_are_refused_and_the_value_stays():
    r = ParamRegistry()
    before = r["BS_POS_A1"]
    with pytest.raises(ParamError, match="outside"):
        r.set("BS_POS_A1", 1e6)
    with pytest.raises(ParamError, match="integer"):
        r.set("BS_FULL_MODEL", 0.5)
    with pytest.raises(ParamError, match="no such"):
        r.set("NOPE", 1.0)
    with pytest.raises(ParamError):
        r.set("BS_POS_A1", math.nan)
    assert r["BS_POS_A1"] == before and r.version == 0


def test_accepted_change_bumps_the_version_and_in_flight_rules_hold():
    r = ParamRegistry()
    assert r.set("BS_POS_A1", 0.8) == 0.8 and r.version == 1
    with pytest.raises(ParamError, match="in flight"):
        r.set("MDL_MASS", 1.5, in_flight=True)
    assert r["MDL_MASS"] == 1.4


def test_indices_are_stable():
    r = ParamRegistry()
    assert [r.index(n) for n in r.names()] == list(range(len(r)))
    assert r.names() == [p.name for p in PARAMETERS]


def test_vehicle_messages_carry_increasing_sequence_numbers(tmp_path):
    """MAVLink's seq advances by one per message (ground stations compute link loss from it)."""
    from pymavlink.dialects.v20 import common as M

    from quadstack.sitl import SitlVehicle

    v = SitlVehicle(1, 1, (0.0, 0.0), tmp_path, ("127.0.0.1", 0), [("127.0.0.1", 9)])
    for _ in range(100):
        v.step()
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    seqs = [m.get_seq() for _address, data in v.endpoint.outbox for m in gcs.parse_buffer(data) or []]
    assert len(seqs) > 50 and all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
    v.close()
