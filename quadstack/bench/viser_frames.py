"""viser's websocket wire format, read by the benchmarks and tests that watch what a browser receives."""

import msgspec.msgpack
import numpy as np
import zstandard

HEADER_BYTES = 16  # two little-endian uint64: decompressed and compressed msgpack sizes


def decode_frame(frame: bytes) -> list[dict]:
    """The messages of one viser websocket frame (viser.infra._infra._message_producer): a 16-byte header
    (decompressed and compressed size of the msgpack, uint64 little-endian), zstd-compressed msgpack of
    {"messages": [...], "timestampSec": ..., "binaryBufferLengths": [...]}, then the raw numpy buffers the
    messages refer to by {"__binary_index": i, "dtype": ...}, each 8-byte aligned. Each message is a dict with
    its class name in "type"; its arrays are flat numpy arrays (the wire carries no shape)."""
    if len(frame) < HEADER_BYTES:
        raise ValueError(f"a viser frame has a {HEADER_BYTES}-byte header, got {len(frame)} bytes")
    size = int.from_bytes(frame[0:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    if HEADER_BYTES + compressed > len(frame):
        raise ValueError(f"frame of {len(frame)} bytes announces {compressed} compressed bytes")
    inner = zstandard.ZstdDecompressor().decompress(frame[HEADER_BYTES:HEADER_BYTES + compressed],
                                                    max_output_size=size)
    payload = msgspec.msgpack.decode(inner)
    buffers, offset = [], HEADER_BYTES + compressed
    for length in payload.get("binaryBufferLengths", ()):
        offset += -offset % 8
        if offset + length > len(frame):
            raise ValueError(f"frame of {len(frame)} bytes announces a buffer to byte {offset + length}")
        buffers.append(frame[offset:offset + length])
        offset += length
    return [_with_arrays(m, buffers) for m in payload["messages"]]


def _with_arrays(value, buffers: list[bytes]):
    """value with every binary placeholder replaced by its numpy array."""
    if isinstance(value, dict):
        if "__binary_index" in value:
            return np.frombuffer(buffers[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
        return {k: _with_arrays(v, buffers) for k, v in value.items()}
    if isinstance(value, list):
        return [_with_arrays(v, buffers) for v in value]
    return value
