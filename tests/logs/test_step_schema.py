"""logs/ handed a small step record of its own (no flight stack anywhere): the shared-memory row, the
in-memory record and the MCAP topics are all generated from the schema, so a field added to the record
appears in the in-memory record and in the log's messages with no other edit."""

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from logs import topics
from logs.flight_log import FlightLogger
from logs.row_encoder import RowEncoder
from logs.row_ring import RowStore
from logs.step_schema import Array, Choice, Column, Nullable, Number, StepSchema, Text, Topic

MODES = (b'"idle"', b'"busy"')


def _schema(gathered: list[Column]) -> StepSchema:
    """A cart's record: every gathered column is an array of /cart/state, beside the handed numbers."""
    handed = (Column("time_ns", 1, "ns", "", "time", integer=True),
              Column("mode", 1, "1", "", "0 idle, 1 busy", integer=True),
              Column("sample_ns", 1, "ns", "", "time of this step's sample; -1: none", integer=True),
              Column("load", 1, "kg", "", "the load"))
    arrays = (Column("wheels", 2, "rad/s", "wheels 1..2", "wheel speeds"),)
    derived = (Column("speed", 1, "m/s", "K_E", "norm of the velocity"),)
    state = {"mode": Choice("mode", MODES), "load": Number("load"), "wheels": Array("wheels"),
             **{c.name: Array(c.name) for c in gathered}, "speed": Number("speed"), "kind": Text(b'"cart"')}
    json_schema = {"title": "test.Cart", "type": "object"}
    sample = {"first_wheel": Number("wheels", 0), "maybe": Nullable("velocity")}
    return StepSchema(handed, tuple(gathered), arrays, (
        Topic("/cart/state", json_schema, (state,)),
        Topic("/cart/sample", {"title": "test.Sample", "type": "object"}, (sample,), when="sample_ns")),
        time="time_ns", derived=derived,
        derive=lambda column: {"speed": np.linalg.norm(column("velocity"), axis=1)})


BASE = [Column("position", 3, "m", "K_E", "where"), Column("velocity", 3, "m/s", "K_E", "how fast")]


def _fly(schema: StepSchema, sink, steps: int = 5) -> list[np.ndarray]:
    """Publish `steps` rows into sink (a RowStore or a FlightLogger); the gathered arrays change in place."""
    arrays = [np.zeros(c.size) for c in schema.gathered]
    sink.bind(arrays)
    for k in range(steps):
        for j, a in enumerate(arrays):
            a[:] = np.arange(a.size) + 10.0 * k + j
        if k == 3:
            arrays[1][:] = np.nan
        wheels = np.array([k, -k], float)
        while sink.publish(sink.table_address, wheels, 1_000_000 * k, k % 2, 1_000_000 * k if k % 2 else -1,
                           0.5 * k) < 0:
            sink.grow()
    return arrays


def test_the_in_memory_record_holds_every_column_of_the_schema():
    schema = _schema(BASE)
    store = RowStore(schema, capacity=2)  # grows twice on the way
    _fly(schema, store)
    assert len(store) == 5
    assert store.column("time_ns")[:, 0].tolist() == [0, 1e6, 2e6, 3e6, 4e6]
    assert store.column("position")[2].tolist() == [20.0, 21.0, 22.0]
    assert store.column("wheels")[4].tolist() == [4.0, -4.0] and store.column("load")[4, 0] == 2.0


def test_the_topics_are_generated_from_the_schema():
    schema = _schema(BASE)
    store = RowStore(schema)
    _fly(schema, store)
    batches = {b.topic: b for b in RowEncoder(schema).encode(store.rows)}
    states = [orjson.loads(p) for p in batches["/cart/state"].payloads()]
    assert states[2] == {"mode": "idle", "load": 1.0, "wheels": [2.0, -2.0], "position": [20.0, 21.0, 22.0],
                         "velocity": [21.0, 22.0, 23.0], "speed": pytest.approx(np.linalg.norm([21, 22, 23]), rel=1e-6),
                         "kind": "cart"}
    assert states[3]["mode"] == "busy" and states[3]["velocity"] == [None, None, None]
    assert batches["/cart/state"].log_times.tolist() == [0, 1_000_000, 2_000_000, 3_000_000, 4_000_000]
    samples = batches["/cart/sample"]
    assert samples.log_times.tolist() == [1_000_000, 3_000_000]  # the rows whose sample_ns is set, at its time
    assert [orjson.loads(p) for p in samples.payloads()] == [{"first_wheel": 1.0, "maybe": [11.0, 12.0, 13.0]},
                                                             {"first_wheel": 3.0, "maybe": None}]


def test_a_field_added_to_the_record_appears_in_memory_and_in_the_log_with_no_other_edit():
    schema = _schema([*BASE, Column("battery", 2, "V", "", "cell voltages")])
    store = RowStore(schema)
    _fly(schema, store)
    assert store.column("battery")[1].tolist() == [12.0, 13.0]
    state = orjson.loads(RowEncoder(schema).encode(store.rows)[0].payloads()[1])
    assert state["battery"] == [12.0, 13.0] and state["position"] == [10.0, 11.0, 12.0]


class _Params:
    version = 0

    def values(self) -> dict[str, float]:
        return {"CART_MASS": 3.0}


def test_a_flight_log_of_the_small_schema(tmp_path):
    """The writer process registers the schema's topics and topics.py's events, and writes the rows."""
    schema = _schema(BASE)
    path = tmp_path / "cart.mcap"
    log = FlightLogger(path, schema, {"software_version": "0", "seed": "1"}, _Params(), name="cart")
    _fly(schema, log, steps=300)
    log.log_line(2, "done")
    log.close()
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = [(c.topic, m.log_time, orjson.loads(m.data)) for _, c, m in reader.iter_messages()]
    states = [m for m in messages if m[0] == "/cart/state"]
    assert len(states) == 300 and states[299][2]["position"] == [2990.0, 2991.0, 2992.0]
    assert sum(m[0] == "/cart/sample" for m in messages) == 150
    assert [m[2]["values"] for m in messages if m[0] == topics.PARAMS] == [{"CART_MASS": 3.0}]
    assert [m[2]["message"] for m in messages if m[0] == topics.LOG] == ["done"]


def test_a_schema_naming_an_unknown_column_is_refused():
    with pytest.raises(ValueError, match="no column 'nowhere'"):
        StepSchema((Column("t", 1, "ns", "", "time", integer=True),), (), (),
                   (Topic("/x", {"title": "x"}, ({"a": Array("nowhere")},)),), time="t")
    with pytest.raises(ValueError, match="not an integer column"):
        StepSchema((Column("t", 1, "ns", "", "time"),), (), (), (), time="t")
