"""The SITL's saved parameter files (quadstack/sitl.py load_params): a damaged file is one line, never a traceback
nor a silent flight on defaults; unknown names and refused or non-numeric values are warnings."""

import json

import pytest

from flightstack.params import ParamRegistry
from quadstack.sitl import SitlError, load_params


@pytest.mark.parametrize("content", [b"\x00\xff\x13garbage", b'{"BS_POS_A1": 1.0', b"[1, 2, 3]", b'"text"', b""])
def test_a_damaged_parameter_file_is_one_line(tmp_path, content):
    path = tmp_path / "vehicle-1.json"
    path.write_bytes(content)
    with pytest.raises(SitlError) as refused:
        load_params(ParamRegistry(), path)
    message = str(refused.value)
    assert message.startswith(f"{path}: not a parameter file") and "\n" not in message


def test_entries_that_cannot_be_applied_are_warnings_and_the_rest_applies(tmp_path):
    path = tmp_path / "vehicle-1.json"
    path.write_text(json.dumps({"BS_POS_A1": 1.5, "NO_SUCH_PARAM": 1.0, "BS_POS_A2": "fast", "BS_ATT_A1": True,
                                "BS_ATT_A2": -1e30}))
    registry = ParamRegistry()
    warnings = load_params(registry, path)
    assert registry["BS_POS_A1"] == 1.5
    assert len(warnings) == 4 and all(w.startswith(f"{path}: ") for w in warnings)
    assert any("NO_SUCH_PARAM" in w for w in warnings) and any("'fast' is not a number" in w for w in warnings)


def test_no_file_is_the_defaults(tmp_path):
    registry = ParamRegistry()
    assert load_params(registry, tmp_path / "missing.json") == []
    assert registry.values() == ParamRegistry().values()
