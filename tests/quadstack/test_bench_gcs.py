"""`quadstack bench gcs`'s frame decoding and counting, on frames made by viser's own code: its message
producer (the coroutine that writes every websocket frame) fed with scene messages, and a live
ViserServer read by a plain websocket client. If viser's wire format changes, these break."""

import asyncio
import socket
import time
from collections import Counter

import numpy as np
import pytest
import viser
from viser import _messages
from viser.infra._async_message_buffer import AsyncMessageBuffer
from viser.infra._infra import _message_producer

from quadstack.bench.gcs import FrameSummary, pose_rates, summarize_frame
from quadstack.bench.viser_frames import decode_frame


class _RecordingSocket:
    def __init__(self):
        self.frames: list[bytes] = []

    async def send(self, data: bytes) -> None:
        self.frames.append(data)


def _produce(batches: list[list[_messages.Message]]) -> list[bytes]:
    """The websocket frames viser's producer writes for `batches`, each pushed after the previous was sent."""

    async def main() -> list[bytes]:
        buffer = AsyncMessageBuffer(asyncio.get_running_loop(), persistent_messages=False)
        ws = _RecordingSocket()
        task = asyncio.create_task(_message_producer(ws, buffer, 0))
        for batch in batches:
            sent = len(ws.frames)
            for message in batch:
                buffer.push(message)
            buffer.flush()
            end = time.monotonic() + 30  # wall seconds: the producer is this loop's other task
            while len(ws.frames) == sent and time.monotonic() < end:
                await asyncio.sleep(0.005)
            await asyncio.sleep(0.03)  # past the 1/60 s window: the next batch gets its own frame
        buffer.set_done()
        await asyncio.wait_for(task, 30.0)
        return ws.frames

    return asyncio.run(main())


def _frame_message(name: str) -> _messages.FrameMessage:
    props = _messages.FrameProps(show_axes=False, axes_length=0.5, axes_radius=0.025, origin_radius=0.05,
                                 origin_color=(236, 236, 0), scale=1.0)
    return _messages.FrameMessage(name=name, props=props)


def _trail(name: str, n: int) -> _messages.LineSegmentsMessage:
    points = np.random.default_rng(1).random((n, 2, 3)).astype(np.float32)
    colors = np.full((n, 2, 3), 200, np.uint8)
    props = _messages.LineSegmentsProps(points=points, thickness=0.012, colors=colors, scale=1.0,
                                        thickness_units="world")
    return _messages.LineSegmentsMessage(name=name, props=props)


def test_one_frame_batches_many_messages_and_only_vehicle_nodes_count():
    batch = [_frame_message("/vehicles/1"), _frame_message("/vehicles/12"),
             _messages.SetPositionMessage("/vehicles/1", (0.5, -1.0, 1.5)),
             _messages.SetOrientationMessage("/vehicles/1", (1.0, 0.0, 0.0, 0.0)),
             _messages.SetPositionMessage("/vehicles/12", (1.0, 2.0, 0.0)),
             _messages.SetPositionMessage("/vehicles/1/body", (0.0, 0.0, 0.1)),  # a child, not the vehicle
             _messages.SetPositionMessage("/setpoints/1", (0.0, 0.0, 1.5)),
             _messages.SceneNodeUpdateMessage("/vehicles/12", {"position": (1.0, 2.0, 0.5)}),
             _trail("/trails/1", 299)]  # numpy buffers follow the compressed msgpack
    frames = _produce([batch])
    assert len(frames) == 1  # viser sends a window of queued messages as one websocket frame
    messages = decode_frame(frames[0])
    assert [m["type"] for m in messages] == [type(m).__name__ for m in batch]
    assert messages[2]["name"] == "/vehicles/1" and tuple(messages[2]["position"]) == (0.5, -1.0, 1.5)

    s = summarize_frame(frames[0])
    assert s.nbytes == len(frames[0]) > 299 * 2 * 3 * 4  # the trail's raw float32 points are in the frame
    assert s.messages == len(batch)
    assert s.created == {1, 12}
    assert s.positions == {1: 1, 12: 2}
    assert s.orientations == {1: 1}
    assert s.last_position == {1: (0.5, -1.0, 1.5), 12: (1.0, 2.0, 0.5)}


def test_updates_are_counted_across_frames():
    batches = [[_messages.SetPositionMessage(f"/vehicles/{v}", (0.0, 0.0, 0.1 * k)) for v in (1, 2)]
               for k in range(1, 6)]
    batches[2].append(_messages.SetPositionMessage("/vehicles/3", (0.0, 0.0, 1.0)))
    frames = _produce(batches)
    assert len(frames) == 5
    summaries = [summarize_frame(f) for f in frames]
    total = Counter()
    for s in summaries:
        total.update(s.positions)
    assert total == {1: 5, 2: 5, 3: 1}
    assert summaries[-1].last_position[2] == pytest.approx((0.0, 0.0, 0.5))


def test_a_frame_that_is_not_viser_format_is_refused_and_text_is_ignored():
    with pytest.raises(ValueError):
        decode_frame(b"\x00" * 10)
    with pytest.raises(ValueError):
        decode_frame((10).to_bytes(8, "little") + (1000).to_bytes(8, "little") + b"x")
    assert summarize_frame("hello").positions == {}


def _summary(positions: dict, nbytes: int = 1000) -> FrameSummary:
    s = FrameSummary(nbytes)
    s.positions.update(positions)
    return s


def test_pose_rates_over_a_window():
    frames = [(t / 10, _summary({1: 1, 2: 1} if t % 2 else {1: 1})) for t in range(0, 30)]  # 3 s at 10 frames/s
    r = pose_rates(frames, 1.0, 2.0, [1, 2, 3])  # frames at 1.0 .. 1.9
    assert r["pose_hz"] == {1: 10.0, 2: 5.0, 3: 0.0}
    assert (r["pose_hz_min"], r["pose_hz_median"], r["pose_hz_max"]) == (0.0, 5.0, 10.0)
    assert r["ws_frames_per_s"] == 10.0
    assert r["ws_kbytes_per_s"] == 10.0
    with pytest.raises(ValueError):
        pose_rates(frames, 1.0, 1.0, [1])


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_frames_of_a_live_viser_server_count_each_position_assignment():
    """The app's path: a frame node "/vehicles/7" moved by `handle.position = ...`, read off the
    websocket as the browser gets it."""
    from websockets.sync.client import connect

    server = viser.ViserServer(host="127.0.0.1", port=_free_tcp_port(), verbose=False)
    try:
        frame = server.scene.add_frame("/vehicles/7", show_axes=False)
        summaries: list[FrameSummary] = []
        with connect(f"ws://127.0.0.1:{server.get_port()}", subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None) as ws:

            def receive(seconds: float, until=None, created: int | None = None) -> None:
                """Frames for `seconds`, or until one carries position `until` of node 7, or creates node
                `created`."""
                end = time.monotonic() + seconds
                while (left := end - time.monotonic()) > 0:
                    try:
                        summaries.append(summarize_frame(ws.recv(timeout=left)))
                    except TimeoutError:
                        return
                    if until is not None and summaries[-1].last_position.get(7) == pytest.approx(until):
                        return
                    if created is not None and created in summaries[-1].created:
                        return

            receive(30.0, created=7)  # the replayed scene
            assert 7 in set().union(*(s.created for s in summaries))
            replayed = sum(s.positions[7] for s in summaries)
            for k in range(1, 6):
                frame.position = (0.1 * k, 0.0, 1.0)
                frame.position = (0.1 * k, 0.0, 1.0)  # unchanged: viser sends nothing
                receive(30.0, until=(0.1 * k, 0.0, 1.0))  # one at a time: viser merges updates still queued
            receive(0.5)
        assert sum(s.positions[7] for s in summaries) - replayed == 5
        last = [s.last_position[7] for s in summaries if 7 in s.last_position][-1]
        assert last == pytest.approx((0.5, 0.0, 1.0))
    finally:
        server.stop()
