"""A step record's schema, handed to the flight log by whoever owns the record: its columns and its topics.

The flight log knows no flight stack: a `StepSchema` tells it what one row holds and how each topic's
messages are made of it. Every column is declared once with its name, shape, unit and frame. A row is, in
order: the numbers handed over with each step (`handed`), the arrays bound once and gathered from memory at
each step (`gathered`, views of arrays their owners update in place), then the arrays handed over with each
step (`arrays`). The writer may add `derived` columns computed from a block of rows (`derive`).

A topic's message is its JSON with holes, written as a dict whose leaves are constants or hole specs: `Array`
(a column's numbers as a JSON array), `Number` (one element of a column), `Choice` (one of a few JSON texts,
by an integer column), `Nullable` (a column as an array, or null where it is NaN) and `Text` (a constant text
in a hole, so that messages of one topic share one template). Per-step topics have one message per row (or
several, interleaved, for a topic whose `messages` lists several); a sampled topic has one for each row
whose `when` column is >= 0, at the time that column holds.
"""

from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import numpy as np

from packing.layout import Layout


class Column(NamedTuple):
    """One field of the record: shape (an int: a vector), SI unit ("1": a count, flag or index), frame
    ("" when none applies) and what it is. integer: its values are integers (times in ns, flags, tags)."""

    name: str
    shape: int | tuple[int, ...]
    unit: str
    frame: str
    doc: str
    integer: bool = False

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


class Array(NamedTuple):
    """A hole: the column's numbers (or those of part of it) as a JSON array; column may name several
    consecutive columns, whose numbers form one array."""

    column: str | tuple[str, ...]
    part: slice = slice(None)


class Number(NamedTuple):
    """A hole: element k of the column as a JSON number."""

    column: str
    k: int = 0


class Choice(NamedTuple):
    """A hole: texts[value] for the integer column's value (JSON texts)."""

    column: str
    texts: tuple[bytes, ...]


class Nullable(NamedTuple):
    """A hole: the column as a JSON array, or null in the rows where its first element is NaN."""

    column: str


class Text(NamedTuple):
    """A hole holding the same JSON text in every message."""

    text: bytes


Hole = Array | Number | Choice | Nullable | Text


class Topic(NamedTuple):
    """A topic of the log: its JSON schema, its message(s) per row, and, for a sampled topic, the integer
    column that holds each sample's time (ns; -1: no sample in this row)."""

    name: str
    schema: dict
    messages: tuple[dict, ...]
    when: str | None = None


@dataclass(frozen=True, eq=False)
class StepSchema:
    """What a row holds and how the log's per-step and sampled topics are made of it. time: the integer
    column that is each row's log time (ns). derive(columns) -> {name: (n, size) array} for the derived
    columns, given `columns(name)`: the rows' (n, size) float64 view of a row column."""

    handed: tuple[Column, ...]
    gathered: tuple[Column, ...]
    arrays: tuple[Column, ...]
    topics: tuple[Topic, ...]
    time: str
    derived: tuple[Column, ...] = ()
    derive: Callable[[Callable[[str], np.ndarray]], dict[str, np.ndarray]] = field(default=lambda columns: {})

    def __post_init__(self):
        for c in self.handed:
            if c.size != 1:
                raise ValueError(f"handed column {c.name!r} is not a number")
        layout = Layout([(c.name, c.shape) for c in self.row_columns])  # checks the names are unique
        object.__setattr__(self, "row", layout)
        object.__setattr__(self, "columns", {c.name: c for c in (*self.row_columns, *self.derived)})
        if self.columns[self.time].integer is not True:
            raise ValueError(f"the time column {self.time!r} is not an integer column")
        for topic in self.topics:
            for message in topic.messages:
                for hole in holes(message):
                    for name in () if isinstance(hole, Text) else columns_of(hole):
                        if name not in self.columns:
                            raise ValueError(f"topic {topic.name}: no column {name!r}")

    @property
    def row_columns(self) -> tuple[Column, ...]:
        return (*self.handed, *self.gathered, *self.arrays)

    @property
    def row_size(self) -> int:
        return self.row.size

    @property
    def gathered_span(self) -> slice:
        """The row's columns gathered from bound views."""
        if not self.gathered:
            return slice(len(self.handed), len(self.handed))
        return self.row.span(self.gathered[0].name, self.gathered[-1].name)


def holes(message) -> list[Hole]:
    """The hole specs of a message spec, in the order of its JSON text (dicts keep their keys' order)."""
    if isinstance(message, (Array, Number, Choice, Nullable, Text)):
        return [message]
    if isinstance(message, dict):
        return [h for value in message.values() for h in holes(value)]
    if isinstance(message, list):
        return [h for value in message for h in holes(value)]
    return []


def columns_of(hole: Hole) -> tuple[str, ...]:
    """The column names a hole reads."""
    return hole.column if isinstance(hole.column, tuple) else (hole.column,)


def check_columns(schema: StepSchema, views: Sequence[np.ndarray]) -> None:
    """Raise unless views (1-D float64) fill the gathered columns exactly, in order."""
    span = schema.gathered_span
    if any(v.ndim != 1 or v.dtype != np.float64 for v in views):
        raise ValueError("gathered views must be 1-D float64 arrays")
    if sum(v.size for v in views) != span.stop - span.start:
        raise ValueError(f"views of {sum(v.size for v in views)} numbers for {span.stop - span.start} gathered columns")
