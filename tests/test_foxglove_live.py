"""The live Foxglove WebSocket server (Publisher(serve=…)) seen by a plain `websockets` client
speaking the Foxglove WebSocket protocol: advertise → subscribe → a points message arrives.

foxglove-sdk 0.30 names the subprotocol `foxglove.sdk.v1` and refuses the older name
`foxglove.websocket.v1` (HTTP 400); the messages are those of foxglove.websocket.v1. The client
offers both, as current Foxglove and Lichtblick do."""
import asyncio
import json
import struct

import numpy as np
import pytest
import websockets
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

from backend.links import open_link
from backend.mcap_recorder import Publisher
from backend.session import RobotSession

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01   # server → client binary opcode: subscription id u32, log time u64, payload


async def first_points(port: int):
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels = {}
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        assert info["op"] == "serverInfo"
        # read-only: nothing a viewer could send to a robot is offered
        assert not {"clientPublish", "parameters", "parametersSubscribe", "services"} & set(
            info["capabilities"]
        )
        while "/live/points" not in channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if message["op"] == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
        points = channels["/live/points"]
        assert points["schemaName"] == "foxglove.PointCloud" and points["encoding"] == "protobuf"
        await ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": points["id"]}]})
        )
        while True:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                return set(channels), subscription, log_time, frame[13:]


def test_a_client_subscribes_and_gets_points():
    publisher = Publisher(serve=("127.0.0.1", 0))
    session = RobotSession(open_link("sim://demo", seed=2, speed=1), name="live")
    try:
        publisher.attach(session)
        session.start()
        topics, subscription, log_time, payload = asyncio.run(first_points(publisher.port))
    finally:
        session.stop()
        publisher.close()
    assert {"/live/scan", "/live/tf", "/live/obstacles", "/live/log", "/live/link/rx"} <= topics
    assert subscription == 7 and log_time > 0
    cloud = PointCloud.FromString(payload)   # Foxglove's own schema package decodes it
    assert cloud.frame_id == "live/odom" and len(cloud.data) // cloud.point_stride > 0
    xyz = np.frombuffer(
        cloud.data, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f8"), ("s", "<u4")])
    )
    assert np.isfinite(xyz["x"]).all() and (np.abs(xyz["x"]) < 20).all()


def test_only_the_channels_a_viewer_subscribed_to_are_built():
    # no recording, one viewer on the points: the scan (say) is never built or sent
    publisher = Publisher(serve=("127.0.0.1", 0))
    session = RobotSession(open_link("sim://demo", seed=2, speed=1), name="live")
    try:
        robot = publisher.attach(session)
        session.start()
        asyncio.run(first_points(publisher.port))
    finally:
        session.stop()
        publisher.close()
    assert robot.counts["point_messages"] >= 1 and robot.counts["points"] > 0
    assert session.stats().planar_scans > 0 and robot.counts["scans"] == 0


def test_the_server_binds_loopback_by_default():
    from app.main import parse_args

    assert parse_args(["--headless", "--duration", "1", "--foxglove", "8765"]).foxglove == (
        "127.0.0.1",
        8765,
    )
    assert parse_args(["--headless", "--duration", "1", "--foxglove", "0.0.0.0:9"]).foxglove == (
        "0.0.0.0",
        9,
    )


def test_a_taken_port_is_one_line():
    first = Publisher(serve=("127.0.0.1", 0))
    try:
        with pytest.raises(Exception) as err:
            Publisher(serve=("127.0.0.1", first.port))
        assert "cannot start the Foxglove server" in str(err.value) and "\n" not in str(err.value)
    finally:
        first.close()


def test_the_old_subprotocol_name_alone_is_refused():
    publisher = Publisher(serve=("127.0.0.1", 0))

    async def old_only():
        async with websockets.connect(
            f"ws://127.0.0.1:{publisher.port}", subprotocols=["foxglove.websocket.v1"]
        ):
            pass
    try:
        with pytest.raises(websockets.exceptions.InvalidStatus):
            asyncio.run(old_only())
    finally:
        publisher.close()
