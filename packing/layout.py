"""A packed layout: named fields laid end to end in one flat float64 array, declared once.

Compiled kernels take flat arrays (numba's per-argument cost, not arithmetic, sets their speed); a Layout
names each field's slice and shape so that the code packing an array, the kernel reading it and the tools
decoding it use the same offsets. Slices and shape tuples are module-level constants numba freezes, so a
kernel indexing with them compiles to the same code as with literal offsets. Declaring a layout checks it
(names unique, sizes positive, the expected total size), so a bad layout fails at import time.
"""

import math
from typing import Iterable

import numpy as np


class LayoutError(ValueError):
    """A layout that does not hold: a duplicate name, an empty field, a size other than the expected one."""


class Layout:
    """Fields (name, shape) laid end to end: field k starts where field k - 1 ends. shape: an int (a vector)
    or a tuple (the field is that array, C order). size: the total the caller expects, checked."""

    def __init__(self, fields: Iterable[tuple[str, int | tuple[int, ...]]], size: int | None = None):
        self.slices: dict[str, slice] = {}
        self.shapes: dict[str, tuple[int, ...]] = {}
        offset = 0
        for name, shape in fields:
            shape = (shape,) if isinstance(shape, int) else tuple(shape)
            count = math.prod(shape)
            if name in self.slices:
                raise LayoutError(f"field {name!r} declared twice")
            if count <= 0:
                raise LayoutError(f"field {name!r} has no elements: shape {shape}")
            self.slices[name], self.shapes[name] = slice(offset, offset + count), shape
            offset += count
        self.size = offset
        if size is not None and size != self.size:
            raise LayoutError(f"the fields take {self.size} elements, {size} expected")

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __iter__(self):
        return iter(self.slices)

    def __len__(self) -> int:
        return len(self.slices)

    def start(self, name: str) -> int:
        return self.slices[name].start

    def count(self, name: str) -> int:
        """Elements of the field."""
        s = self.slices[name]
        return s.stop - s.start

    def span(self, first: str, last: str) -> slice:
        """The slice from field first's start to field last's end (first declared before last)."""
        a, b = self.slices[first], self.slices[last]
        if a.start > b.start:
            raise LayoutError(f"{first!r} is declared after {last!r}")
        return slice(a.start, b.stop)

    def view(self, array: np.ndarray, name: str) -> np.ndarray:
        """The field of a packed array (its last axis the layout), in the field's shape: a view."""
        return array[..., self.slices[name]].reshape(array.shape[:-1] + self.shapes[name])

    def views(self, array: np.ndarray) -> dict[str, np.ndarray]:
        """Every field of a packed array, by name (views)."""
        if array.shape[-1] != self.size:
            raise LayoutError(f"an array of {array.shape[-1]} elements for a layout of {self.size}")
        return {name: self.view(array, name) for name in self.slices}

    def pack(self, **values) -> np.ndarray:
        """A new float64 array of the layout from every field's value (anything of the field's size)."""
        if set(values) != set(self.slices):
            raise LayoutError(f"fields {sorted(set(self.slices) ^ set(values))} missing or unknown")
        out = np.empty(self.size)
        for name, value in values.items():
            out[self.slices[name]] = np.ravel(value)
        return out

