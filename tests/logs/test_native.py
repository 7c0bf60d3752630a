"""logs/native.py's intrinsics do what the logger relies on, so a numba or llvmlite upgrade that changes
them fails here first."""

import numpy as np
from numba import carray, njit

from logs.native import WORD, copy_word, float64_pointer, int64_pointer, load_acquire, store_release, store_word


@njit
def _through_pointers(ints_address, floats_address):
    ints = carray(int64_pointer(ints_address), 2)
    floats = carray(float64_pointer(floats_address), 3)
    floats[2] = floats[0] + floats[1]
    ints[1] = ints[0] * 2
    return ints[1]


@njit
def _counts(address, value):
    store_release(address, value)
    return load_acquire(address)


@njit
def _words(destination, source, value_at, value):
    copy_word(destination, source)
    store_word(value_at, value)


def test_pointers_read_and_write_the_memory_at_an_address():
    ints, floats = np.array([21, 0], np.int64), np.array([1.5, 2.25, 0.0])
    assert _through_pointers(ints.ctypes.data, floats.ctypes.data) == 42
    assert ints[1] == 42 and floats[2] == 3.75


def test_release_store_and_acquire_load_of_a_count():
    counts = np.zeros(2, np.int64)
    assert _counts(counts.ctypes.data + 8, 12345) == 12345 and counts.tolist() == [0, 12345]


def test_unaligned_word_copy_and_store():
    source = np.frombuffer(bytes(range(1, 20)), np.uint8).copy()
    out = np.zeros(24, np.uint8)
    _words(out.ctypes.data + 1, source.ctypes.data + 3, out.ctypes.data + 13, 0x0102030405060708)
    assert WORD == 8
    assert out[1:9].tolist() == list(range(4, 12)) and out[0] == 0 and out[9] == 0
    assert out[13:21].tolist() == [8, 7, 6, 5, 4, 3, 2, 1]  # little-endian
