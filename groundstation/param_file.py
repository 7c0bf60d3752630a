"""Parameter files: write QGroundControl's .params format; read it, MAVProxy's `NAME VALUE` files and the
SITL's own JSON (DATA_DIR/params/vehicle-K.json); compare two parameter sets. Text in, text out.

Values are the vehicle's: REAL32 parameters are float32 on the wire, so a file's float is written with the
shortest digits that read back as that float32, and comparisons round both sides to float32 first.
"""

import json
import math
import re
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as M

INT_TYPES = {M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16,
             M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT64, M.MAV_PARAM_TYPE_UINT64}
FLOAT_TYPES = {M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_REAL64}
NAME = re.compile(r"[A-Z0-9_]{1,16}")  # MAVLink's param_id holds 16 characters


class ParamDifference(NamedTuple):
    name: str
    a: float | None  # None: the parameter is missing on that side
    b: float | None


def _check_name(name: str) -> str:
    if not NAME.fullmatch(name):
        raise ValueError(f"bad parameter name {name!r} (upper-case, digits, '_', at most 16 characters)")
    return name


def _value_text(name: str, value: float, param_type: int) -> str:
    if param_type in INT_TYPES:
        if value != int(value):
            raise ValueError(f"{name}: integer parameter with value {value}")
        return str(int(value))
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return str(np.float32(value))  # shortest digits that read back as this float32
    if param_type == M.MAV_PARAM_TYPE_REAL64:
        return repr(float(value))
    raise ValueError(f"{name}: unknown MAV_PARAM_TYPE {param_type}")


def format_qgc(values: dict[str, tuple[float, int]], system_id: int, component_id: int = 1) -> str:
    """QGroundControl .params text; `values` maps name to (value, MAV_PARAM_TYPE). Lines sorted by name."""
    lines = [f"# Onboard parameters for Vehicle {system_id}", "#", "# Stack: quadstack", "#",
             "# Vehicle-Id Component-Id Name Value Type"]
    for name in sorted(values):
        value, param_type = values[name]
        text = _value_text(_check_name(name), value, param_type)
        lines.append(f"{system_id}\t{component_id}\t{name}\t{text}\t{param_type}")
    return "\n".join(lines) + "\n"


def _number(raw: str | float) -> float:
    value = float(raw)
    if not math.isfinite(value):
        raise ValueError(f"value {raw} is not finite")
    return value


def _parse_json(text: str) -> dict[str, float]:
    def pairs(items):
        out = {}
        for name, value in items:
            if name in out:
                raise ValueError(f"duplicate parameter {name!r}")
            out[name] = value
        return out

    try:
        data = json.loads(text, object_pairs_hook=pairs)
    except json.JSONDecodeError as err:
        raise ValueError(f"line {err.lineno}: {err.msg}") from None
    out = {}
    for name, value in data.items():
        _check_name(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: value {value!r} is not a number")
        out[name] = _number(value)
    return out


def _parse_line(fields: list[str]) -> tuple[str, float]:
    if len(fields) == 2:  # MAVProxy: NAME VALUE
        name, value_text = fields
        return _check_name(name), _number(value_text)
    system_id, component_id, name, value_text, type_text = fields  # QGC: sys comp NAME VALUE TYPE
    if not (system_id.isdigit() and component_id.isdigit() and type_text.isdigit()):
        raise ValueError("vehicle id, component id and type must be integers")
    param_type, value = int(type_text), _number(value_text)
    if param_type not in INT_TYPES | FLOAT_TYPES:
        raise ValueError(f"unknown MAV_PARAM_TYPE {param_type}")
    if param_type in INT_TYPES and value != int(value):
        raise ValueError(f"integer parameter with value {value_text}")
    return _check_name(name), value


def parse(text: str) -> dict[str, float]:
    """Name -> value from QGC .params, MAVProxy param or SITL JSON text; ValueError names the bad line."""
    if text.lstrip().startswith("{"):
        return _parse_json(text)
    out: dict[str, float] = {}
    columns = None  # 5 (QGC) or 2 (MAVProxy), fixed by the first parameter line
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        if columns is None:
            columns = len(fields)
        try:
            if columns not in (2, 5):
                raise ValueError(f"expected 2 (NAME VALUE) or 5 (QGC) columns, got {columns}")
            if len(fields) != columns:
                raise ValueError(f"expected {columns} columns like the first parameter line, got {len(fields)}")
            name, value = _parse_line(fields)
            if name in out:
                raise ValueError(f"duplicate parameter {name}")
        except ValueError as err:
            raise ValueError(f"line {number}: {err}: {line.strip()!r}") from None
        out[name] = value
    return out


def _float32(value: float) -> float:
    return float(np.float32(value))


def compare(a: dict[str, float], b: dict[str, float], rel_tol: float = 1e-6,
            abs_tol: float = 1e-9) -> list[ParamDifference]:
    """Parameters that differ (after rounding both to float32) or exist on one side only, sorted by name."""
    diffs = []
    for name in sorted(a.keys() | b.keys()):
        va, vb = a.get(name), b.get(name)
        if va is None or vb is None or not math.isclose(_float32(va), _float32(vb), rel_tol=rel_tol, abs_tol=abs_tol):
            diffs.append(ParamDifference(name, va, vb))
    return diffs


def _cell(value: float | None) -> str:
    if value is None:
        return "—"
    return str(int(value)) if value == int(value) and abs(value) < 2**53 else str(np.float32(value))


def compare_markdown(diffs: list[ParamDifference], a_label: str, b_label: str) -> str:
    """Markdown table name | a | b of `compare`'s result ("—" where missing), or "no differences"."""
    if not diffs:
        return "no differences"

    def escape(text: str) -> str:
        return text.replace("|", "\\|")

    lines = [f"| name | {escape(a_label)} | {escape(b_label)} |", "|---|---:|---:|"]
    lines += [f"| {d.name} | {_cell(d.a)} | {_cell(d.b)} |" for d in diffs]
    return "\n".join(lines)
