"""Many JSON messages of one shape at once, framed as MCAP Message records, for the flight log's writer.

A `Template` is a message's JSON with holes; a `Field` holds one hole's text for every message: one buffer
of bytes and each message's (start, end) in it. `frame` lays the messages out as MCAP Message records (opcode,
length, channel id, sequence 0, log time = publish time, then the JSON) in one compiled pass over the bytes.
The pentagon flight's 275,583 messages take 0.25 s to format and frame this way (0.07 s of it the compiled
pass), against 0.40 s with `template % texts` and one writer call per message; the flight log makes about
400,000 messages per second of a headless flight.

Fields come from numpy arrays (`rows_field`: orjson formats the whole array once, each row's text is found
between its separators), from a choice among a few constant texts (`choice_field`), or from a list of texts
(`list_field`). Floats go out at float32 precision: the shortest text that reads back as the float32 value
(about 7 significant digits, what PX4's ulog keeps), which halves the text to format and compress.
"""

from typing import NamedTuple, Sequence

import numpy as np
import orjson
from numba import njit

from logs.mcap_writer import MESSAGE_RECORD_HEAD, OP_MESSAGE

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
        self._joined = np.frombuffer(b"".join(self.parts), np.uint8)
        self._part_ends = np.cumsum([len(p) for p in self.parts]).astype(np.int64)

    def frame(self, fields: Sequence[Field], channel_id: int, log_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The messages' MCAP Message records laid end to end (uint8) and each record's offset in them."""
        if len(fields) != self.holes:
            raise ValueError(f"{len(fields)} fields for {self.holes} holes")
        n = len(log_times)
        buffer = np.frombuffer(b"".join(f.buffer for f in fields), np.uint8)
        base = np.cumsum([0] + [len(f.buffer) for f in fields[:-1]]).astype(np.int64)[:, None]
        starts = np.array([f.starts for f in fields], np.int64).reshape(self.holes, n) + base
        ends = np.array([f.ends for f in fields], np.int64).reshape(self.holes, n) + base
        sizes = MESSAGE_RECORD_HEAD + len(self._joined) + (ends - starts).sum(axis=0)
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(sizes, out=offsets[1:])
        out = np.empty(offsets[-1], np.uint8)
        _frame(self._joined, self._part_ends, buffer, starts, ends, channel_id, np.asarray(log_times, np.int64),
               offsets, out)
        return out, offsets[:-1]

    def payloads(self, fields: Sequence[Field]) -> list[bytes]:
        """The messages' JSON texts (what `frame` puts after each record's head)."""
        records, offsets = self.frame(fields, 0, np.zeros(len(fields[0].starts), np.int64))
        data = records.tobytes()
        bounds = [*offsets.tolist(), len(data)]
        return [data[a + MESSAGE_RECORD_HEAD:b] for a, b in zip(bounds, bounds[1:])]


@njit(cache=True)
def _put(out, at, value, size):
    for b in range(size):
        out[at + b] = (value >> (8 * b)) & 0xFF


@njit(cache=True)
def _frame(parts, part_ends, buffer, starts, ends, channel_id, log_times, offsets, out):
    """out[offsets[i]:offsets[i + 1]] <- record i: the Message record's head, then the template's parts and
    the fields' texts alternately."""
    for i in range(log_times.shape[0]):
        p = offsets[i]
        out[p] = OP_MESSAGE
        _put(out, p + 1, offsets[i + 1] - p - 9, 8)  # content length: all but the opcode and this length
        _put(out, p + 9, channel_id, 2)
        _put(out, p + 11, 0, 4)  # sequence
        _put(out, p + 15, log_times[i], 8)
        _put(out, p + 23, log_times[i], 8)  # publish time = log time
        p += MESSAGE_RECORD_HEAD
        q = 0
        for j in range(part_ends.shape[0]):
            size = part_ends[j] - q
            out[p:p + size] = parts[q:part_ends[j]]
            p += size
            q = part_ends[j]
            if j < starts.shape[0]:
                size = ends[j, i] - starts[j, i]
                out[p:p + size] = buffer[starts[j, i]:ends[j, i]]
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
