"""Parameter files: QGC .params written so every float32 reads back exactly, MAVProxy and SITL JSON files
read, malformed lines refused by number, comparisons blind to float32 rounding."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from pymavlink.mavparm import MAVParmDict

from flightstack.params import ParamRegistry
from groundstation.param_file import ParamDifference, compare, compare_markdown, format_qgc, parse


def registry_values(registry: ParamRegistry) -> dict[str, tuple[float, int]]:
    """What a download from the vehicle gives: value and wire type per name."""
    return {name: (registry[name], M.MAV_PARAM_TYPE_INT32 if registry.declaration(name).kind is int
                   else M.MAV_PARAM_TYPE_REAL32) for name in registry.names()}


def test_qgc_header_and_lines_sorted_by_name():
    text = format_qgc({"B_INT": (3, M.MAV_PARAM_TYPE_INT32), "A_FLOAT": (0.1, M.MAV_PARAM_TYPE_REAL32)}, 7, 2)
    assert text.splitlines() == ["# Onboard parameters for Vehicle 7", "#", "# Stack: quadstack", "#",
                                 "# Vehicle-Id Component-Id Name Value Type",
                                 "7\t2\tA_FLOAT\t0.1\t9", "7\t2\tB_INT\t3\t6"]
    assert text.endswith("\n")


def test_every_registry_parameter_round_trips_exactly_through_qgc():
    registry = ParamRegistry()
    registry.set("BS_POS_A1", 1.0 / 3.0)
    registry.set("POS_SOURCE", 1)
    values = registry_values(registry)
    text = format_qgc(values, 1)
    back = parse(text)
    assert sorted(back) == sorted(registry.names())
    for name, (value, param_type) in values.items():
        if param_type == M.MAV_PARAM_TYPE_INT32:
            assert back[name] == value and f"\t{name}\t{int(value)}\t6" in text
        else:
            assert np.float32(back[name]) == np.float32(value), name
    assert compare(back, registry.values(), rel_tol=0.0, abs_tol=0.0) == []


def test_random_float32_bit_patterns_round_trip_exactly():
    """Beyond the registry: any finite float32, from subnormals to 3.4e38, comes back bit for bit."""
    bits = np.random.default_rng(3).integers(0, 2**32, 20000, dtype=np.uint64).astype(np.uint32)
    wire = bits.view(np.float32)
    wire = wire[np.isfinite(wire)]
    values = {f"P{k}": (float(v), M.MAV_PARAM_TYPE_REAL32) for k, v in enumerate(wire)}
    back = parse(format_qgc(values, 1))
    assert all(np.float32(back[f"P{k}"]).tobytes() == v.tobytes() for k, v in enumerate(wire))


def test_integers_are_written_without_a_decimal_point_and_real64_keeps_its_digits():
    text = format_qgc({"I8": (-5.0, M.MAV_PARAM_TYPE_INT8), "U32": (4000000000, M.MAV_PARAM_TYPE_UINT32),
                       "R64": (0.1 + 0.2, M.MAV_PARAM_TYPE_REAL64)}, 1)
    assert "\tI8\t-5\t2" in text and "\tU32\t4000000000\t5" in text
    assert parse(text) == {"I8": -5.0, "U32": 4000000000.0, "R64": 0.1 + 0.2}


@pytest.mark.parametrize("values, match", [
    ({"TOO_LONG_FOR_MAVLINK": (1.0, M.MAV_PARAM_TYPE_REAL32)}, "bad parameter name"),
    ({"lower": (1.0, M.MAV_PARAM_TYPE_REAL32)}, "bad parameter name"),
    ({"HALF": (0.5, M.MAV_PARAM_TYPE_INT32)}, "HALF: integer parameter"),
    ({"ODD": (1.0, 42)}, "ODD: unknown MAV_PARAM_TYPE 42"),
])
def test_format_refuses_what_the_file_could_not_carry(values, match):
    with pytest.raises(ValueError, match=match):
        format_qgc(values, 1)


def test_mavproxy_file_as_mavproxy_writes_it(tmp_path):
    params = MAVParmDict()
    params.update({"BS_POS_A1": 0.7, "MDL_MASS": 1.4, "BS_FULL_MODEL": 1})
    path = tmp_path / "saved.parm"
    params.save(str(path))
    assert parse(path.read_text()) == {"BS_POS_A1": 0.7, "MDL_MASS": 1.4, "BS_FULL_MODEL": 1.0}


def test_mavproxy_style_with_comments_blank_lines_and_commas():
    text = "# tuned 2024-05-01\n\nBS_POS_A1   0.8   # was 0.7\nBS_ATT_A1 12\nMDL_LIFT_B,3.05e-05\n"
    assert parse(text) == {"BS_POS_A1": 0.8, "BS_ATT_A1": 12.0, "MDL_LIFT_B": 3.05e-05}


def test_sitl_json_file(tmp_path):
    from quadstack.sitl import SitlVehicle

    v = SitlVehicle(1, 1, (0.0, 0.0), tmp_path, ("127.0.0.1", 0), [])
    registry = v.vehicle.stack.params
    registry.set("MIS_TAKEOFF_ALT", 1.5)
    registry.set("FS_GCS_ACTION", 0)
    v.close()
    assert parse(v.param_file.read_text()) == registry.values()


def test_empty_text_is_no_parameters():
    assert parse("") == {} and parse("# Onboard parameters for Vehicle 1\n#\n") == {}


QGC = format_qgc({"A_ONE": (1.0, M.MAV_PARAM_TYPE_REAL32), "B_TWO": (2, M.MAV_PARAM_TYPE_INT32)}, 1)


@pytest.mark.parametrize("text, match", [
    (QGC + "1\t1\tC_THREE\t3.0\n", r"line 8: expected 5 columns .* got 4"),
    (QGC + "1\t1\tC_THREE\tthree\t9\n", "line 8: could not convert"),
    (QGC + "1\t1\tC_THREE\t3.5\t6\n", "line 8: integer parameter with value 3.5"),
    (QGC + "1\t1\tC_THREE\t3\t42\n", "line 8: unknown MAV_PARAM_TYPE 42"),
    (QGC + "x\t1\tC_THREE\t3\t9\n", "line 8: vehicle id, component id and type must be integers"),
    (QGC + "1\t1\tA_NAME_OF_17_CHRS\t3\t9\n", "line 8: bad parameter name 'A_NAME_OF_17_CHRS'"),
    (QGC + "1\t1\tA_ONE\t3\t9\n", "line 8: duplicate parameter A_ONE"),
    (QGC + "1\t1\tC_THREE\tnan\t9\n", "line 8: value nan is not finite"),
    ("BS_POS_A1 0.8\n\nbs_att_a1 12\n", "line 3: bad parameter name 'bs_att_a1'"),
    ("BS_POS_A1 0.8\nBS_ATT_A1 12 3\n", "line 2: expected 2 columns"),
    ("# comment\nBS_POS_A1\n", r"line 2: expected 2 \(NAME VALUE\) or 5 \(QGC\) columns, got 1"),
    ('{\n "BS_POS_A1": 0.8,\n "BS_ATT_A1" 12\n}\n', "line 3: Expecting ':' delimiter"),
    ('{"BS_POS_A1": "fast"}', "BS_POS_A1: value 'fast' is not a number"),
    ('{"BS_POS_A1": true}', "BS_POS_A1: value True is not a number"),
    ('{"A_NAME_OF_17_CHRS": 1}', "bad parameter name"),
    ('{"BS_POS_A1": 1, "BS_POS_A1": 2}', "duplicate parameter 'BS_POS_A1'"),
    ('{"BS_POS_A1": 1}\n{"BS_ATT_A1": 2}\n', "line 2: Extra data"),
])
def test_malformed_input_is_refused_with_its_line(text, match):
    with pytest.raises(ValueError, match=match):
        parse(text)


def test_compare_lists_differences_and_one_sided_names_sorted():
    a = {"SAME": 1.0, "CHANGED": 0.5, "ONLY_A": 2.0, "NEAR": 100.0}
    b = {"SAME": 1.0, "CHANGED": 0.6, "ONLY_B": 3.0, "NEAR": 100.00001}
    assert compare(a, b) == [ParamDifference("CHANGED", 0.5, 0.6), ParamDifference("ONLY_A", 2.0, None),
                             ParamDifference("ONLY_B", None, 3.0)]
    assert compare(a, b, rel_tol=0.0, abs_tol=0.0)[1] == ParamDifference("NEAR", 100.0, 100.00001)


def test_compare_ignores_float32_rounding_even_without_tolerance():
    """The registry's double 0.1 and the 0.10000000149 the vehicle sent back are one value."""
    assert compare({"X": 0.1, "Y": 2.0 / 3.0}, {"X": float(np.float32(0.1)), "Y": float(np.float32(2.0 / 3.0))},
                   rel_tol=0.0, abs_tol=0.0) == []
    assert compare({"X": 1.0}, {"X": float(np.nextafter(np.float32(1.0), np.float32(2.0)))},
                   rel_tol=0.0, abs_tol=0.0) == [ParamDifference("X", 1.0, 1.0000001192092896)]


def test_compare_absolute_tolerance_near_zero():
    assert compare({"Z": 0.0}, {"Z": 1e-10}) == []
    assert compare({"Z": 0.0}, {"Z": 1e-8}) == [ParamDifference("Z", 0.0, 1e-8)]


def test_compare_markdown_table():
    diffs = compare({"BS_POS_A1": 0.7, "MDL_MASS": 1.4, "POS_SOURCE": 0}, {"BS_POS_A1": 0.8, "POS_SOURCE": 1})
    assert compare_markdown(diffs, "vehicle 1", "tuned|v2.params") == (
        "| name | vehicle 1 | tuned\\|v2.params |\n"
        "|---|---:|---:|\n"
        "| BS_POS_A1 | 0.7 | 0.8 |\n"
        "| MDL_MASS | 1.4 | — |\n"
        "| POS_SOURCE | 0 | 1 |")
    assert compare_markdown([], "vehicle 1", "file") == "no differences"
