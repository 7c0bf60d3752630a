"""`quadstack bench gcs`'s frame decoding and counting, on frames made by viser's own code: its message
producer (the coroutine that writes every websocket frame) fed with scene messages, and a live
ViserServer, drawn by the ground station's FleetView, read by a plain websocket client. If viser's wire
format changes, these break."""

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

from groundstation.fleet_view import ADD_SETTLE_S, FleetView
from quadstack.bench.gcs import FrameReader, FrameSummary, pose_rates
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


def test_one_frame_batches_many_messages_and_its_arrays_are_decoded():
    batch = [_frame_message("/vehicles/1"), _frame_message("/vehicles/12"),
             _messages.SetPositionMessage("/vehicles/1", (0.5, -1.0, 1.5)),
             _messages.SceneNodeUpdateMessage("/vehicles/12", {"position": (1.0, 2.0, 0.5)}),
             _trail("/trails/1", 299), _trail("/trails/2", 7)]  # numpy buffers follow the compressed msgpack
    frames = _produce([batch])
    assert len(frames) == 1  # viser sends a window of queued messages as one websocket frame
    messages = decode_frame(frames[0])
    assert [m["type"] for m in messages] == [type(m).__name__ for m in batch]
    assert messages[2]["name"] == "/vehicles/1" and tuple(messages[2]["position"]) == (0.5, -1.0, 1.5)
    for sent, got in zip(batch[-2:], messages[-2:]):
        np.testing.assert_array_equal(got["props"]["points"].reshape(-1, 2, 3), sent.props.points)
        np.testing.assert_array_equal(got["props"]["colors"].reshape(-1, 2, 3), sent.props.colors)

    s = FrameReader().summarize(frames[0])
    assert s.nbytes == len(frames[0]) > 306 * 2 * 3 * 4  # the trails' raw float32 points are in the frame
    assert s.messages == len(batch)
    assert s.created == {1, 12}
    assert s.positions == {}  # a label anchor's position is not the model's pose


def test_a_frame_that_is_not_viser_format_is_refused_and_text_is_ignored():
    with pytest.raises(ValueError):
        decode_frame(b"\x00" * 10)
    with pytest.raises(ValueError):
        decode_frame((10).to_bytes(8, "little") + (1000).to_bytes(8, "little") + b"x")
    assert FrameReader().summarize("hello").positions == {}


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


def test_a_live_fleet_view_counts_the_poses_of_each_vehicle_that_moved():
    """The app's path: the ground station's FleetView on a live viser server, read off the websocket as the
    browser gets it; vehicles added out of order, one moved every frame, the other every second frame."""
    from websockets.sync.client import connect

    server = viser.ViserServer(host="127.0.0.1", port=_free_tcp_port(), verbose=False)
    fleet = FleetView(server.scene)
    reader = FrameReader()
    summaries: list[FrameSummary] = []
    level = (1.0, 0.0, 0.0, 0.0)
    try:
        with connect(f"ws://127.0.0.1:{server.get_port()}", subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None) as ws:

            def receive(until) -> None:
                """Frames until vehicle 12's model is at `until` (m)."""
                end = time.monotonic() + 30
                while (left := end - time.monotonic()) > 0:
                    summaries.append(reader.summarize(ws.recv(timeout=left)))
                    if summaries[-1].last_position.get(12) == pytest.approx(until):
                        return
                raise AssertionError(f"vehicle 12 never at {until}")

            for sid in (12, 1):
                fleet.add(sid)
                fleet.set_pose(sid, (0.0, 0.0, 0.1 * sid), level)
            fleet.draw(0.0)  # the nodes are made once no vehicle appeared for ADD_SETTLE_S
            with server.atomic():
                fleet.draw(ADD_SETTLE_S)
            receive((0.0, 0.0, 1.2))
            assert reader.rows == [1, 12]
            for k in range(1, 6):
                fleet.set_pose(12, (0.1 * k, 0.0, 1.0), level)
                if k % 2:
                    fleet.set_pose(1, (0.0, 0.1 * k, 1.0), level)
                with server.atomic():
                    fleet.draw(ADD_SETTLE_S + k)
                receive((0.1 * k, 0.0, 1.0))  # one at a time: viser merges updates still queued
        total, turned = Counter(), Counter()
        for s in summaries:
            total.update(s.positions)
            turned.update(s.orientations)
        assert total == {12: 6, 1: 4}  # the first drawn pose, then every move
        assert turned == {12: 1, 1: 1}  # the attitude never changed after the first
        assert set().union(*(s.created for s in summaries)) == {1, 12}
    finally:
        server.stop()
