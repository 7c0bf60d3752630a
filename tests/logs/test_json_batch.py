"""logs/json_batch.py: batches of JSON messages from arrays, framed as MCAP Message records, against orjson's
messages one by one and McapWriter.add_message's records."""

import io

import numpy as np
import orjson
import pytest

from logs.json_batch import (
    HOLE,
    WORD,
    Field,
    FieldTable,
    Template,
    choice_field,
    elements,
    list_field,
    nullable_rows_field,
    rows_field,
)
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


def test_elements_and_their_runs_are_rows_fields_texts():
    """One orjson call for a whole matrix: each element's text, and a run of columns' text, are what
    rows_field gives for those columns (NaN as null, ints as ints)."""
    a = RNG.normal(size=(50, 6)) * 10.0 ** RNG.integers(-12, 12, (50, 6))
    a[[3, 17], 2] = np.nan
    texts = elements(a)
    data = texts.buffer
    for c0, c1 in ((0, 0), (2, 2), (1, 4), (0, 5)):
        expected = rows_field(a[:, c0:c1 + 1])
        for i in range(len(a)):
            assert data[texts.starts[c0, i]:texts.ends[c1, i]] == expected.buffer[expected.starts[i]:expected.ends[i]]
    integers = RNG.integers(-10**12, 10**12, (9, 3))
    ints = elements(integers)
    assert [int(ints.buffer[ints.starts[1, i]:ints.ends[1, i]]) for i in range(9)] == integers[:, 1].tolist()


def test_a_field_table_holds_each_buffer_once_and_frames_as_the_fields_do():
    n = 40
    shared = elements(RNG.normal(size=(n, 3)))
    choice = choice_field([b'"p"', b'"qq"'], np.arange(n) % 2)
    table = FieldTable()
    first, other = table.add(shared), table.add(choice)
    assert (first, other) == (0, 3)
    again = table.add(Field(shared.buffer, shared.starts[2], shared.ends[2]))
    buffer, starts, ends = table.arrays()
    assert len(buffer) == len(shared.buffer) + len(choice.buffer) + WORD  # the shared buffer once, padded
    template = Template({"x": HOLE, "k": HOLE, "z": HOLE})
    times = np.arange(n)
    records, _ = template.frame_table(buffer, starts[[0, other, again]], ends[[0, other, again]], 1, times)
    fields = [Field(shared.buffer, shared.starts[0], shared.ends[0]), choice,
              Field(shared.buffer, shared.starts[2], shared.ends[2])]
    assert np.array_equal(records, template.frame(fields, 1, times)[0])
    with pytest.raises(ValueError):  # unpadded: the word copies would read past it
        template.frame_table(buffer[:-WORD], starts[[0, other, again]], ends[[0, other, again]], 1, times)
