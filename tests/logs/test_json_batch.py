"""logs/json_batch.py: batches of JSON messages from arrays, framed as MCAP Message records, against orjson's
messages one by one and McapWriter.add_message's records."""

import io

import numpy as np
import orjson

from logs.json_batch import HOLE, Template, choice_field, list_field, nullable_rows_field, rows_field
from logs.mcap_writer import McapWriter

RNG = np.random.default_rng(7)


def _f32(a) -> list:
    """float64 values as the batch writes them, read back: the float32 nearest (orjson's shortest text of it)."""
    a = np.asarray(a, np.float32)
    out = orjson.loads(orjson.dumps(a.reshape(-1), option=orjson.OPT_SERIALIZE_NUMPY))
    return out[0] if a.ndim == 0 else np.array(out).reshape(a.shape).tolist()


def test_fields_of_1_2_and_3_dimensional_arrays_nulls_and_choices_fill_their_holes():
    n = 7
    scalar, vector, matrix = RNG.normal(size=n) * 1e3, RNG.normal(size=(n, 3)), RNG.normal(size=(n, 2, 4)) * 1e-9
    innovation = RNG.normal(size=(n, 3))
    innovation[[1, 4]] = np.nan
    counts, kinds = RNG.integers(-5, 5, n), RNG.integers(0, 3, n)
    template = Template({"s": HOLE, "v": [HOLE], "m": [[HOLE]], "i": HOLE, "c": HOLE, "k": HOLE, "t": HOLE,
                         "fixed": {"frame": "world"}})
    names = [b'"a"', b'"bb"', b"null"]
    texts = [orjson.dumps({"j": j}) for j in range(n)]
    payloads = template.payloads([rows_field(scalar), rows_field(vector), rows_field(matrix),
                                  nullable_rows_field(innovation), rows_field(counts), choice_field(names, kinds),
                                  list_field(texts)])
    for j, payload in enumerate(payloads):
        message = orjson.loads(payload)
        assert message == {"s": _f32(scalar[j]), "v": _f32(vector[j]), "m": _f32(matrix[j]),
                           "i": None if j in (1, 4) else _f32(innovation[j]), "c": int(counts[j]),
                           "k": orjson.loads(names[kinds[j]]), "t": {"j": j}, "fixed": {"frame": "world"}}


def test_one_row_reads_back_as_its_float32_values():
    a = np.array([[np.pi, -0.0, 1e-30, 3.4e38]])
    (payload,) = Template({"a": [HOLE]}).payloads([rows_field(a)])
    assert np.array_equal(np.array(orjson.loads(payload)["a"], np.float32), a[0].astype(np.float32))


def test_framed_records_are_the_records_add_message_writes():
    n = 300
    times = np.cumsum(RNG.integers(1, 10_000_000, n))
    template = Template({"x": [HOLE], "name": HOLE})
    fields = [rows_field(RNG.normal(size=(n, 3))), choice_field([b'"p"', b'"q"'], np.arange(n) % 2)]
    payloads = template.payloads(fields)
    files = []
    for batched in (False, True):
        out = io.BytesIO()
        writer = McapWriter(out, chunk_size=1 << 30, clock=lambda: 0.0)
        writer.start("p", "l")
        channel = writer.register_channel("/x", "json", writer.register_schema("s", "jsonschema", b"{}"))
        if batched:
            writer.add_records(channel, times, *template.frame(fields, channel, times))
        else:
            for t, data in zip(times.tolist(), payloads):
                writer.add_message(channel, t, data, t)
        writer.finish()
        files.append(out.getvalue())
    assert files[0] == files[1]
