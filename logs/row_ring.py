"""Rows of a step record in a ring of float64 rows, and the one compiled call that publishes a row.

The ring: the written count (rows published, int64) at byte 0, the consumed count (rows its reader is done
with) at byte 64, a cache line apart so that two processes' stores do not contend for one line; then
`capacity` rows of the schema's row size. Row r lives in slot r % capacity. The publisher writes the next
row and then advances the written count with release ordering, so a reader in another process that sees the
count sees the row.

The publisher is compiled for the schema's row: its handed numbers and arrays are the call's arguments
(numba converts an argument in 10-30 ns; a tuple of them costs 3-4 times more), and the addresses of the
gathered views sit in a table that the caller keeps alive. Its source is generated from the schema and
cached by numba under a name unique to that source.
"""

import functools
import hashlib

import numpy as np
from numba import carray, njit, types

from logs.native import float64_pointer, int64_pointer, load_acquire, store_release
from logs.step_schema import StepSchema, check_columns

WRITTEN_AT, CONSUMED_AT, ROWS_AT = 0, 64, 128
_F8 = types.Array(types.float64, 1, "C", readonly=True)
#: The table's head: the ring's address, its capacity (rows), the number m of gathered views; then m triples
#: (address, size, stride in elements) of the views.
TABLE_HEAD = 3


def ring_bytes(schema: StepSchema, capacity: int) -> int:
    return ROWS_AT + capacity * schema.row_size * 8


def ring_views(buffer, schema: StepSchema, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """The ring's (2,) int64 counts (written, consumed) and its (capacity, row size) rows, views of buffer."""
    counts = np.ndarray((2,), np.int64, buffer, WRITTEN_AT, (CONSUMED_AT - WRITTEN_AT,))
    return counts, np.ndarray((capacity, schema.row_size), np.float64, buffer, ROWS_AT)


def gather_table(schema: StepSchema, rows: np.ndarray, views: list[np.ndarray]) -> np.ndarray:
    """The publisher's table for the ring whose rows are `rows` (a ring_views view) and the gathered views
    (1-D float64, filling the gathered columns in order; kept alive by the caller)."""
    check_columns(schema, views)
    return np.array([rows.ctypes.data - ROWS_AT, len(rows), len(views),
                     *(x for v in views for x in (v.ctypes.data, v.size, v.strides[0] // 8))], np.int64)


_SOURCE = '''
def {name}(table, {arguments}):
    head = carray(int64_pointer(table), TABLE_HEAD)
    ring, capacity, gathered = head[0], head[1], head[2]
    written = carray(int64_pointer(ring + WRITTEN_AT), 1)[0]  # only the publishing process writes it
    if written - load_acquire(ring + CONSUMED_AT) >= capacity:
        return -1
    row = carray(float64_pointer(ring + ROWS_AT + (written % capacity) * {row_bytes}), {row_size})
{handed}
    gather = carray(int64_pointer(table + TABLE_HEAD * 8), (gathered, 3))
    i = {gathered_start}
    for g in range(gathered):
        size, stride = gather[g, 1], gather[g, 2]
        src = carray(float64_pointer(gather[g, 0]), (size - 1) * stride + 1)
        for j in range(size):
            row[i + j] = src[j * stride]
        i += size
{arrays}
    store_release(ring + WRITTEN_AT, written + 1)
    return written + 1
'''


@functools.cache
def publisher(schema: StepSchema):
    """The compiled entry point publish(table_address, *arrays, *handed) -> rows written so far, or -1 if the
    ring is full: arrays are the schema's handed arrays (C-contiguous float64), handed its numbers (int for
    integer columns, float otherwise), in declaration order. The entry point skips the dispatcher's type
    resolution (0.3 us a call): pass exactly those types."""
    arrays = [f"a{k}" for k in range(len(schema.arrays))]
    handed = [f"n{k}" for k in range(len(schema.handed))]
    array_lines = []
    for k, column in enumerate(schema.arrays):
        start = schema.row.start(column.name)
        array_lines.append(f"    for j in range({column.size}):\n        row[{start} + j] = a{k}[j]")
    body = _SOURCE.format(name="{name}", arguments=", ".join(arrays + handed), row_bytes=schema.row_size * 8,
                          row_size=schema.row_size, gathered_start=schema.gathered_span.start,
                          handed="\n".join(f"    row[{schema.row.start(c.name)}] = n{k}"
                                           for k, c in enumerate(schema.handed)),
                          arrays="\n".join(array_lines))
    name = "publish_row_" + hashlib.sha256(body.encode()).hexdigest()[:16]  # numba's cache file is named after it
    namespace = {"__name__": __name__, "carray": carray, "int64_pointer": int64_pointer, "float64_pointer": float64_pointer,
                 "load_acquire": load_acquire, "store_release": store_release, "TABLE_HEAD": TABLE_HEAD,
                 "WRITTEN_AT": WRITTEN_AT, "CONSUMED_AT": CONSUMED_AT, "ROWS_AT": ROWS_AT}
    exec(compile(body.format(name=name), __file__, "exec"), namespace)
    signature = types.int64(types.int64, *[_F8] * len(arrays),
                            *(types.int64 if c.integer else types.float64 for c in schema.handed))
    kernel = njit(signature, cache=True)(namespace[name])
    return kernel.overloads[kernel.signatures[0]].entry_point


class RowStore:
    """A schema's rows kept in this process's memory (the in-memory record), filled by the same compiled
    `publish` as the shared ring: a ring nobody consumes, which grows (doubles) when full."""

    def __init__(self, schema: StepSchema, capacity: int = 4096):
        self.schema = schema
        self.publish = publisher(schema)
        self._views: list[np.ndarray] = []
        self._allocate(capacity)

    def _allocate(self, capacity: int) -> None:
        old = getattr(self, "_rows", None)
        self._buffer = np.zeros(ring_bytes(self.schema, capacity), np.uint8)
        self._counts, rows = ring_views(self._buffer, self.schema, capacity)
        if old is not None:
            rows[:len(old)] = old
            self._counts[0] = len(old)
        self._rows = rows
        if self._views:
            self.bind(self._views)

    def bind(self, views: list[np.ndarray]) -> None:
        """Bind the gathered columns to these views (see FlightLogger.bind); kept alive here."""
        self._views = list(views)
        self._table = gather_table(self.schema, self._rows, self._views)
        self.table_address = self._table.ctypes.data

    def grow(self) -> None:
        """Double the capacity (`publish` returned -1: full); table_address changes."""
        self._allocate(2 * len(self._rows))

    def __len__(self) -> int:
        return int(self._counts[0])

    @property
    def rows(self) -> np.ndarray:
        """The rows published so far (a view)."""
        return self._rows[:len(self)]

    def column(self, name: str) -> np.ndarray:
        """A column of every row, (n, *shape) (a view)."""
        return self.schema.row.view(self.rows, name)
