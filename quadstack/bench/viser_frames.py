"""viser's websocket wire format, read by the benchmarks and tests that watch what a browser receives."""

import msgspec.msgpack
import zstandard

HEADER_BYTES = 16  # two little-endian uint64: decompressed and compressed msgpack sizes


def decode_frame(frame: bytes) -> list[dict]:
    """The messages of one viser websocket frame (viser.infra._infra._message_producer): a 16-byte header
    (decompressed and compressed size of the msgpack, uint64 little-endian), zstd-compressed msgpack of
    {"messages": [...], "timestampSec": ..., "binaryBufferLengths": [...]}, then the raw numpy buffers the
    messages refer to by {"__binary_index": i}. Each message is a dict with its class name in "type"."""
    if len(frame) < HEADER_BYTES:
        raise ValueError(f"a viser frame has a {HEADER_BYTES}-byte header, got {len(frame)} bytes")
    size = int.from_bytes(frame[0:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    if HEADER_BYTES + compressed > len(frame):
        raise ValueError(f"frame of {len(frame)} bytes announces {compressed} compressed bytes")
    inner = zstandard.ZstdDecompressor().decompress(frame[HEADER_BYTES:HEADER_BYTES + compressed],
                                                    max_output_size=size)
    payload = msgspec.msgpack.decode(inner)
    return list(payload["messages"])
