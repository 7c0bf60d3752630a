"""The MCAP messages of a block of step rows, generated from a StepSchema's topics.

Each topic's message spec becomes a json_batch Template (its holes cut out); each hole, a run of texts in
one FieldTable. All of a block's numbers are formatted in two orjson calls, each number once: a float32
matrix of the float columns the per-step topics name (row columns in row order, then derived ones) and an
int64 matrix of the integer ones; a hole that names a column (or several consecutive ones) is a run of that
matrix's element texts. Sampled topics format their own rows' columns the same way.
"""

from typing import NamedTuple

import numpy as np

from logs.json_batch import (
    HOLE,
    FieldTable,
    Template,
    choice_field,
    elements,
    nullable_rows_field,
    record_payloads,
)
from logs.step_schema import (
    Array,
    Choice,
    Column,
    Hole,
    Nullable,
    Number,
    StepSchema,
    Text,
    Topic,
    columns_of,
    holes,
)


class Batch(NamedTuple):
    """The messages of one topic from a block of rows: the template's holes filled, message i's hole k with
    buffer[starts[k, i]:ends[k, i]], one message per log time."""

    topic: str
    log_times: np.ndarray  # int64 ns
    template: Template
    buffer: np.ndarray  # uint8
    starts: np.ndarray  # (holes, messages) int64
    ends: np.ndarray

    def records(self, channel_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The MCAP Message records (uint8, laid end to end) and their offsets: McapWriter.add_records' input."""
        return self.template.frame_table(self.buffer, self.starts, self.ends, channel_id, self.log_times)

    def payloads(self) -> list[bytes]:
        return record_payloads(*self.records(0))


def _template(message):
    """The message spec's JSON with each hole a HOLE ("[HOLE]" for an Array)."""
    if isinstance(message, Array):
        return [HOLE]
    if isinstance(message, (Number, Choice, Nullable, Text)):
        return HOLE
    if isinstance(message, dict):
        return {key: _template(value) for key, value in message.items()}
    if isinstance(message, list):
        return [_template(value) for value in message]
    return message


class _Matrix:
    """Where each column of a set lies in a matrix of them (row columns in row order, then derived ones)."""

    def __init__(self, schema: StepSchema, names: set[str]):
        order = [c for c in (*schema.row_columns, *schema.derived) if c.name in names]
        self.columns: list[Column] = order
        self.at: dict[str, int] = {}
        k = 0
        for c in order:
            self.at[c.name] = k
            k += c.size
        self.size = k
        self.derived = [c for c in order if c.name not in schema.row.slices]
        self.row_source = np.concatenate([np.arange(schema.row[c.name].start, schema.row[c.name].stop)
                                          for c in order if c.name in schema.row.slices] or [np.zeros(0, int)])

    def run(self, schema: StepSchema, hole: Array | Number) -> range:
        """The matrix columns of a hole: its columns, consecutive here, or part of them."""
        names = columns_of(hole)
        start = self.at[names[0]]
        stop = start
        for name in names:
            if self.at[name] != stop:
                raise ValueError(f"columns {names} are not consecutive in the record")
            stop += schema.columns[name].size
        columns = range(start, stop)
        return columns[hole.part] if isinstance(hole, Array) else columns[hole.k:hole.k + 1]

    def fill(self, rows: np.ndarray, derived: dict[str, np.ndarray], dtype) -> np.ndarray:
        out = np.empty((len(rows), self.size), dtype)
        n = len(self.row_source)
        if dtype == np.int64:
            out[:, :n] = rows[:, self.row_source].astype(np.int64)
        else:
            out[:, :n] = rows[:, self.row_source]
        for c in self.derived:
            out[:, self.at[c.name]:self.at[c.name] + c.size] = derived[c.name].reshape(len(rows), c.size)
        return out


class _Group:
    """Topics encoded from the same rows (every row, or the rows of one sampled `when` column)."""

    def __init__(self, schema: StepSchema, topics: list[Topic]):
        self.topics = topics
        self.templates: list[Template] = []
        named: dict[bool, set[str]] = {False: set(), True: set()}
        for topic in topics:
            templates = [Template(_template(m)) for m in topic.messages]
            if any(t.parts != templates[0].parts for t in templates):
                raise ValueError(f"topic {topic.name}: its messages must share one template")
            self.templates.append(templates[0])
            for message in topic.messages:
                for hole in holes(message):
                    if isinstance(hole, (Array, Number)):
                        for name in columns_of(hole):
                            named[schema.columns[name].integer].add(name)
        self.floats, self.ints = _Matrix(schema, named[False]), _Matrix(schema, named[True])
        for topic in topics:  # every hole resolves
            for message in topic.messages:
                for hole in holes(message):
                    if isinstance(hole, (Array, Number)):
                        self._matrix(schema, hole).run(schema, hole)

    def _matrix(self, schema: StepSchema, hole: Array | Number) -> _Matrix:
        return self.ints if schema.columns[columns_of(hole)[0]].integer else self.floats

    def encode(self, schema: StepSchema, rows: np.ndarray, derived: dict[str, np.ndarray],
               log_times: np.ndarray) -> list[Batch]:
        n = len(rows)
        table = FieldTable()
        first = {}
        for matrix, dtype in ((self.floats, np.float32), (self.ints, np.int64)):
            if matrix.size:
                first[id(matrix)] = table.add(elements(matrix.fill(rows, derived, dtype)))

        def column(name: str) -> np.ndarray:
            return rows[:, schema.row[name]] if name in schema.row.slices else derived[name].reshape(n, -1)

        def pair(hole: Hole) -> tuple[int, int]:
            """The hole's first and last table rows."""
            if isinstance(hole, (Array, Number)):
                matrix = self._matrix(schema, hole)
                run = matrix.run(schema, hole)
                return first[id(matrix)] + run[0], first[id(matrix)] + run[-1]
            if isinstance(hole, Choice):
                row = table.add(choice_field(hole.texts, column(hole.column)[:, 0].astype(np.int64)))
            elif isinstance(hole, Nullable):
                row = table.add(nullable_rows_field(column(hole.column)))
            else:
                row = table.add(choice_field([hole.text], np.zeros(n, np.int64)))
            return row, row

        pairs = [[[pair(h) for h in holes(m)] for m in topic.messages] for topic in self.topics]
        buffer, starts, ends = table.arrays()
        out = []
        for topic, template, per_message in zip(self.topics, self.templates, pairs):
            k = len(per_message)
            if k == 1:
                first_rows, last_rows = zip(*per_message[0])
                out.append(Batch(topic.name, log_times, template, buffer, starts[list(first_rows)],
                                 ends[list(last_rows)]))
                continue
            topic_starts = np.empty((template.holes, k * n), np.int64)
            topic_ends = np.empty((template.holes, k * n), np.int64)
            for j, message_pairs in enumerate(per_message):  # message j of each row, interleaved
                first_rows, last_rows = zip(*message_pairs)
                topic_starts[:, j::k], topic_ends[:, j::k] = starts[list(first_rows)], ends[list(last_rows)]
            out.append(Batch(topic.name, np.repeat(log_times, k), template, buffer, topic_starts, topic_ends))
        return out


class RowEncoder:
    """Rows (n, row size) -> a Batch per topic: the per-step topics, then the sampled ones that have samples
    in the block, each in the schema's order."""

    def __init__(self, schema: StepSchema):
        self.schema = schema
        self._per_step = _Group(schema, [t for t in schema.topics if t.when is None])
        whens = list(dict.fromkeys(t.when for t in schema.topics if t.when is not None))
        self._sampled = [(when, _Group(schema, [t for t in schema.topics if t.when == when])) for when in whens]

    def encode(self, rows: np.ndarray) -> list[Batch]:
        schema = self.schema
        derived = schema.derive(lambda name: rows[:, schema.row[name]]) if schema.derived else {}
        time_ns = rows[:, schema.row.start(schema.time)].astype(np.int64)
        out = self._per_step.encode(schema, rows, derived, time_ns)
        for when, group in self._sampled:
            at = rows[:, schema.row.start(when)]
            fed = at >= 0
            if fed.any():
                out += group.encode(schema, rows[fed], {k: v[fed] for k, v in derived.items()},
                                    at[fed].astype(np.int64))
        return out
