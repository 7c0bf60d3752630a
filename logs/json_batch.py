"""Many JSON messages of one shape at once, framed as MCAP Message records, for the flight log's writer.

A `Template` is a message's JSON with holes; a `Field` holds one hole's text for every message: one buffer
of bytes and each message's (start, end) in it. `frame` lays the messages out as MCAP Message records (opcode,
length, channel id, sequence 0, log time = publish time, then the JSON) in one compiled pass over the bytes.

Fields come from numpy arrays (`rows_field`: orjson formats the whole array once, each row's text is found
between its separators; `elements`: the same for a whole matrix, each element's text found, so that any
run of its columns is a field), from a choice among a few constant texts (`choice_field`), or from a list of
texts (`list_field`). A `FieldTable` holds a batch's fields in one buffer, for `Template.frame_table`.
Floats go out at float32 precision: the shortest text that reads back as the float32 value (about 7
significant digits, what PX4's ulog keeps), which halves the text to format and compress.

The pentagon flight's 275,575 per-step messages take 0.18 s of CPU to format and frame this way (0.03 s of
it the framing pass), against 0.40 s with `template % texts` and one writer call per message; the flight
log makes about 400,000 messages per second of a headless flight.
"""

from typing import NamedTuple, Sequence

import numpy as np
import orjson
from numba import njit

from logs.mcap_writer import MESSAGE_RECORD_HEAD, OP_MESSAGE
from logs.native import WORD, copy_word, store_word

HOLE = "\x00"  # a template value that is a hole
_OPT = orjson.OPT_SERIALIZE_NUMPY
_COMMA, _OPEN, _CLOSE = ord(","), ord("["), ord("]")


class Field(NamedTuple):
    """One hole's texts: message i's is buffer[starts[i]:ends[i]]."""

    buffer: bytes
    starts: np.ndarray  # int64
    ends: np.ndarray  # int64


class Template:
    """A message's JSON with each HOLE value (a string "\\x00") cut out: parts[0] hole parts[1] hole ... parts[k]."""

    def __init__(self, message: dict):
        self.parts = orjson.dumps(message).split(b'"\\u0000"')
        self.holes = len(self.parts) - 1
        self._joined = np.frombuffer(b"".join(self.parts) + bytes(WORD), np.uint8)
        self._part_ends = np.cumsum([len(p) for p in self.parts]).astype(np.int64)

    def frame(self, fields: Sequence[Field], channel_id: int, log_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The messages' MCAP Message records laid end to end (uint8) and each record's offset in them."""
        if len(fields) != self.holes:
            raise ValueError(f"{len(fields)} fields for {self.holes} holes")
        return self.frame_table(*FieldTable.of(fields), channel_id, log_times)

    def frame_table(self, buffer: np.ndarray, starts: np.ndarray, ends: np.ndarray, channel_id: int,
                    log_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`frame` with the holes' texts given as one buffer (uint8) and (holes, n) starts and ends in it."""
        n = len(log_times)
        if n and ends.max() + WORD > len(buffer):
            raise ValueError("the buffer must reach WORD bytes past its last text (FieldTable's does)")
        sizes = MESSAGE_RECORD_HEAD + self._part_ends[-1] + (ends - starts).sum(axis=0)
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(sizes, out=offsets[1:])
        out = np.empty(offsets[-1] + WORD, np.uint8)  # the last word copied may reach past the last record
        _frame(self._joined, self._part_ends, buffer, starts, ends, channel_id, np.asarray(log_times, np.int64),
               offsets, out)
        return out[:offsets[-1]], offsets[:-1]

    def payloads(self, fields: Sequence[Field]) -> list[bytes]:
        """The messages' JSON texts (what `frame` puts after each record's head)."""
        return record_payloads(*self.frame(fields, 0, np.zeros(len(fields[0].starts), np.int64)))


def record_payloads(records: np.ndarray, offsets: np.ndarray) -> list[bytes]:
    """The JSON texts of Message records laid out by `Template.frame`."""
    data = records.tobytes()
    bounds = [*offsets.tolist(), len(data)]
    return [data[a + MESSAGE_RECORD_HEAD:b] for a, b in zip(bounds, bounds[1:])]


@njit(cache=True)
def _copy(destination, source, size):
    """size bytes from address source to address destination, a word at a time: up to WORD - 1 bytes past
    both ends are read and written, which the next copy overwrites."""
    for k in range(0, size, WORD):
        copy_word(destination + k, source + k)


@njit(cache=True)
def _frame(parts, part_ends, buffer, starts, ends, channel_id, log_times, offsets, out):
    """out[offsets[i]:offsets[i + 1]] <- record i: the Message record's head, then the template's parts and
    the fields' texts alternately. Copies words (short texts: 3x faster than byte loops), so parts and
    buffer are readable, and out writable, WORD bytes past their ends."""
    o, s, b = out.ctypes.data, parts.ctypes.data, buffer.ctypes.data
    for i in range(log_times.shape[0]):
        p = o + offsets[i]
        store_word(p, OP_MESSAGE | ((offsets[i + 1] - offsets[i] - 9) << 8))  # opcode, then 7 bytes of ...
        store_word(p + 8, channel_id << 8)  # ... the content length (all but opcode and length), channel id
        store_word(p + 11, 0)  # sequence 0 (and 4 bytes the log time overwrites)
        store_word(p + 15, log_times[i])
        store_word(p + 23, log_times[i])  # publish time = log time
        p += MESSAGE_RECORD_HEAD
        q = 0
        for j in range(part_ends.shape[0]):
            size = part_ends[j] - q
            _copy(p, s + q, size)
            p += size
            q = part_ends[j]
            if j < starts.shape[0]:
                size = ends[j, i] - starts[j, i]
                _copy(p, b + starts[j, i], size)
                p += size


def rows_field(a: np.ndarray) -> Field:
    """The text of each row of a, without its outer brackets: "v" (1-D), "v1,...,vk" (2-D), "v11,...],[...,vmk"
    (3-D); float64 goes out as float32, NaN as null. The template puts the brackets around the hole."""
    a = a.astype(np.float32, order="C") if a.dtype == np.float64 else np.ascontiguousarray(a)
    text = orjson.dumps(a, option=_OPT)
    starts, ends = np.empty(len(a), np.int64), np.empty(len(a), np.int64)
    _row_bounds(np.frombuffer(text, np.uint8), a.ndim, starts, ends)
    return Field(text, starts, ends)


@njit(cache=True)
def _row_bounds(text, ndim, starts, ends):
    """Where each row's text starts and ends in orjson's text of an ndim-D array: rows are separated by the
    commas at bracket depth 1, and each row's text lies within ndim - 1 brackets of its own."""
    depth, row = 0, 0
    starts[0] = ndim
    for i in range(text.shape[0]):
        c = text[i]
        if c == _OPEN:
            depth += 1
        elif c == _CLOSE:
            depth -= 1
        elif c == _COMMA and depth == 1:
            ends[row] = i - (ndim - 1)
            row += 1
            starts[row] = i + ndim
    ends[row] = text.shape[0] - ndim


class Elements(NamedTuple):
    """The text of a 2-D array (n, k) and each element's: row i's element c is buffer[starts[c, i]:ends[c, i]],
    and its columns c0..c1 are buffer[starts[c0, i]:ends[c1, i]] ("v,...,v", as rows_field's text of them)."""

    buffer: bytes
    starts: np.ndarray  # (k, n) int64
    ends: np.ndarray


def elements(a: np.ndarray) -> Elements:
    """orjson's text of a (n, k) array in one call, float64 as float32 and NaN as null."""
    a = a.astype(np.float32) if a.dtype == np.float64 else np.ascontiguousarray(a)
    text = orjson.dumps(a, option=_OPT)
    starts, ends = np.empty(a.shape, np.int64), np.empty(a.shape, np.int64)
    _element_bounds(np.frombuffer(text, np.uint8), starts, ends)
    return Elements(text, starts.T, ends.T)


@njit(cache=True)
def _element_bounds(text, starts, ends):
    """Where each element's text starts and ends in orjson's text of a 2-D array, (n, k) each: elements are
    separated by the commas at bracket depth 2, rows by the brackets."""
    depth, row, column = 0, 0, 0
    for i in range(text.shape[0]):
        c = text[i]
        if c == _OPEN:
            depth += 1
            if depth == 2:
                column = 0
                starts[row, 0] = i + 1
        elif c == _CLOSE:
            if depth == 2:
                ends[row, column] = i
                row += 1
            depth -= 1
        elif c == _COMMA and depth == 2:
            ends[row, column] = i
            column += 1
            starts[row, column] = i + 1


class FieldTable:
    """The texts of many fields of one batch of messages in one buffer (each distinct buffer once): row r's
    text for message i is buffer[starts[r, i]:ends[r, i]]. A Field adds one row, Elements one per column."""

    def __init__(self):
        self._offsets: dict[int, int] = {}  # id(buffer) -> its offset in the table's buffer
        self._buffers: list[bytes] = []
        self._size = 0
        self._starts: list[np.ndarray] = []
        self._ends: list[np.ndarray] = []
        self._rows = 0

    def add(self, texts: Field | Elements) -> int:
        """Add a field's row (or an Elements' rows); returns its (first) row."""
        offset = self._offsets.get(id(texts.buffer))
        if offset is None:
            offset = self._offsets[id(texts.buffer)] = self._size
            self._buffers.append(texts.buffer)
            self._size += len(texts.buffer)
        starts = np.atleast_2d(texts.starts) + offset
        self._starts.append(starts)
        self._ends.append(np.atleast_2d(texts.ends) + offset)
        row, self._rows = self._rows, self._rows + len(starts)
        return row

    @classmethod
    def of(cls, fields: Sequence[Field]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arrays of a table of these fields, row k field k."""
        table = cls()
        for f in fields:
            table.add(f)
        return table.arrays()

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(buffer uint8, starts (rows, n), ends (rows, n))."""
        buffer = np.frombuffer(b"".join(self._buffers) + bytes(WORD), np.uint8)  # readable WORD bytes past its end
        return buffer, np.concatenate(self._starts), np.concatenate(self._ends)


def nullable_rows_field(a: np.ndarray) -> Field:
    """Each row of a (n, k) as a JSON array "[...]", or null where the row is NaN."""
    rows = rows_field(a)
    missing = np.isnan(a[:, 0])
    null = len(rows.buffer)
    starts = np.where(missing, null, rows.starts - 1)
    ends = np.where(missing, null + 4, rows.ends + 1)
    return Field(rows.buffer + b"null", starts, ends)


def choice_field(choices: Sequence[bytes], index: np.ndarray) -> Field:
    """Message i's text is choices[index[i]] (JSON texts)."""
    ends = np.cumsum([len(c) for c in choices]).astype(np.int64)
    index = np.asarray(index, np.int64)
    return Field(b"".join(choices), (ends - [len(c) for c in choices])[index], ends[index])


def list_field(texts: Sequence[bytes]) -> Field:
    """Message i's text is texts[i]."""
    sizes = np.fromiter(map(len, texts), np.int64, len(texts))
    ends = np.cumsum(sizes)
    return Field(b"".join(texts), ends - sizes, ends)
