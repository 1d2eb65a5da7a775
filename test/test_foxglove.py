"""foxglove_node: a WebSocket client (the `websockets` package, subprotocols foxglove.sdk.v1
and foxglove.websocket.v1) on 127.0.0.1 sees /vr_uav/odom advertised with a ros2msg schema,
subscribes, and decodes what it receives into the odometry the bag holds for those stamps;
the server's time follows /clock. Fed by bag_player (a bag replayed) and by the graph
(vr_uav_bringup --foxglove)."""
import asyncio
import json
import os
from pathlib import Path
import re
import signal
import struct
import subprocess
import sys

import pytest
import websockets

from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py import cdr
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.msg_definitions import message_definition

# Foxglove's WebSocket protocol: foxglove-sdk 0.30 serves it as 'foxglove.sdk.v1' (it answers
# a client offering only the older name 'foxglove.websocket.v1' with HTTP 400); both offered.
SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
ODOM = '/vr_uav/odom'
CLOCK = '/clock'
WANTED_MESSAGES = 40
LIB = Path(sys.prefix) / 'lib' / 'vr_uav_control'
CLIENT_TIMEOUT_S = 120.0
# foxglove-sdk (0.30.3, and its main branch as fetched 2026-12-22) sends a channel's advertise
# before it records the channel as advertised to that client (rust/foxglove/src/websocket/
# connected_client.rs, advertise_channels: send_control_msg, then channels.write().insert): a
# client that subscribes at once can be answered 'Unknown channel ID: N' for a channel it was
# just advertised. The window is the server's, and on a loaded host it spans many round trips
# (six refusals in a row beside a `make demo`), so the client here subscribes again after a
# pause for as long as RESUBSCRIBE_WINDOW_S from the first refusal, as a client must (the status
# is the server's answer, not a lost message); a channel never recorded still fails.
RESUBSCRIBE_PAUSE_S = 0.05
RESUBSCRIBE_WINDOW_S = 10.0
ADVERTISED = set()      # (topic, schema name) of every advertised channel seen


def environment(domain):
    return {**os.environ, 'ROS_DOMAIN_ID': str(domain),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONUNBUFFERED': '1'}


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    root = tmp_path_factory.mktemp('fox')
    extra = root / 'short.yaml'
    extra.write_text('/**:\n  ros__parameters:\n    duration_s: 4.0\n', encoding='utf-8')
    run(resolve_parameters(run_arguments('orchard_row', root / 'run', params_files=[extra])),
        root / 'run')
    return root / 'run' / 'bag'


def start_server(domain, port='0'):
    """foxglove_node on an OS-chosen port; returns (Popen, port) once it says its address."""
    process = subprocess.Popen(
        [str(LIB / 'foxglove_node'), '--ros-args', '-r', '__ns:=/vr_uav', '-p',
         f'port:={port}'], env=environment(domain), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)
    for line in process.stdout:
        found = re.search(r'ws://127\.0\.0\.1:(\d+)', line)
        if found:
            return process, int(found.group(1))
    raise AssertionError(f'foxglove_node exited ({process.wait()}) without serving')


def stop(process):
    """SIGINT by pid, then wait (the test's own processes only)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


async def collect(port, wanted=WANTED_MESSAGES, until_unadvertised=False):
    """Connect, subscribe to /vr_uav/odom once advertised; returns (advertised channel,
    [(log time, payload)], [server times], unadvertised: whether the odom channel was
    withdrawn, waited for when `until_unadvertised`)."""
    received, times, channel, unadvertised = [], [], None, False
    loop, refused_since = asyncio.get_running_loop(), None
    async with websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=list(SUBPROTOCOLS),
                                  max_size=None) as socket:
        assert socket.subprotocol in SUBPROTOCOLS

        async def subscribe():
            await socket.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': 7, 'channelId': channel['id']}]}))

        while len(received) < wanted or (until_unadvertised and not unadvertised):
            frame = await socket.recv()
            if isinstance(frame, str):
                message = json.loads(frame)
                if (message.get('op') == 'unadvertise' and channel is not None
                        and channel['id'] in message['channelIds']):
                    unadvertised = True
                if message.get('op') == 'advertise':
                    ADVERTISED.update((c['topic'], c['schemaName']) for c in message['channels'])
                    for advertised in message['channels']:
                        if advertised['topic'] == ODOM and channel is None:
                            channel = advertised
                            await subscribe()
                if (message.get('op') == 'status' and channel is not None and not unadvertised
                        and message.get('message') == f'Unknown channel ID: {channel["id"]}'):
                    if refused_since is None:
                        refused_since = loop.time()
                    assert loop.time() - refused_since <= RESUBSCRIBE_WINDOW_S, message
                    await asyncio.sleep(RESUBSCRIBE_PAUSE_S)
                    await subscribe()
                continue
            if frame[0] == 0x01:       # message data: subscription id, log time, payload
                subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                assert subscription == 7
                received.append((log_time, bytes(frame[13:])))
            elif frame[0] == 0x02:     # time
                times.append(struct.unpack_from('<Q', frame, 1)[0])
    return channel, received, times, unadvertised


def check(bag_dir, channel, received, times):
    assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
    assert channel['schemaName'] == 'nav_msgs/msg/Odometry'
    assert channel['schema'] == message_definition('nav_msgs/msg/Odometry')
    recorded = {stamp: data for _, stamp, data in BagReader(bag_dir).raw_messages(ODOM)}
    assert len(received) >= WANTED_MESSAGES
    for log_time, payload in received:
        stamp, position, quaternion, velocity, omega = cdr.decode_odom(payload)
        assert stamp == log_time and stamp in recorded
        expected = cdr.decode_odom(recorded[stamp])
        for got, want in zip((position, quaternion, velocity, omega), expected[1:],
                             strict=True):
            assert got.tolist() == want.tolist()
    clocks = {stamp for _, stamp, _ in BagReader(bag_dir).raw_messages(CLOCK)}
    assert len(times) > 0 and set(times) <= clocks
    assert times == sorted(times)


def test_bag_player_into_foxglove(bag):
    domain = os.getpid() % 80 + 10
    server, port = start_server(domain)
    player = None
    try:
        async def scenario():
            client = asyncio.create_task(collect(port, until_unadvertised=True))
            await asyncio.sleep(0)      # the client connects first; the player waits for us
            return await asyncio.wait_for(client, CLIENT_TIMEOUT_S)

        player = subprocess.Popen(
            [str(LIB / 'bag_player'), str(bag), '--clock', '--wait-subscribers', '20'],
            env=environment(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True, start_new_session=True)
        channel, received, times, unadvertised = asyncio.run(scenario())
        assert player.wait(timeout=60) == 0
    finally:
        if player is not None:
            stop(player)
        assert stop(server) == 0
    check(bag, channel, received, times)
    assert unadvertised     # the player's topics left with it
    assert {('/vr_uav/markers', 'visualization_msgs/msg/MarkerArray'),
            ('/vr_uav/tf', 'foxglove.FrameTransforms')} <= ADVERTISED


def test_the_graph_into_foxglove(tmp_path):
    """vr_uav_bringup --foxglove 0 (any free port: the node's log says which)."""
    extra = tmp_path / 'short.yaml'
    # The bridge at nice 0 here: at its default nice 19 it gets ~1 % of a core beside the
    # graph on a loaded 2-core host, and the 8 s run could end before it forwarded 40 odoms.
    extra.write_text('/**:\n  ros__parameters:\n    duration_s: 8.0\n'
                     '/**/foxglove:\n  ros__parameters:\n    nice: 0\n', encoding='utf-8')
    out = tmp_path / 'graph'
    bringup = subprocess.Popen(
        [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', 'orchard_row',
         '--params-file', str(extra), '--out', str(out), '--foxglove', '0'],
        env=environment(os.getpid() % 80 + 11), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True)
    try:
        port = asyncio.run(asyncio.wait_for(served_port(out / 'logs' / 'foxglove.log',
                                                        bringup), CLIENT_TIMEOUT_S))
        channel, received, times, _ = asyncio.run(asyncio.wait_for(collect(port),
                                                                   CLIENT_TIMEOUT_S))
        output, errors = bringup.communicate(timeout=600)
    finally:
        stop(bringup)
    assert bringup.returncode == 0, errors
    check(out / 'bag', channel, received, times)


async def served_port(log, process):
    while process.poll() is None:
        found = re.search(r'ws://127\.0\.0\.1:(\d+)', log.read_text(encoding='utf-8')
                          if log.exists() else '')
        if found:
            return int(found.group(1))
        await asyncio.sleep(0.05)
    raise AssertionError(f'vr_uav_bringup exited ({process.returncode}) before serving')


async def refusing_server(refusals):
    """A stand-in for foxglove-sdk's advertise-before-record window: advertises the odom
    channel, answers the first `refusals` subscribes with 'Unknown channel ID', then sends
    WANTED_MESSAGES data frames. Returns (server, port, subscribes seen)."""
    seen = []

    async def handler(connection):
        await connection.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': 6, 'topic': ODOM, 'encoding': 'cdr', 'schemaName': 'nav_msgs/msg/Odometry',
             'schema': '', 'schemaEncoding': 'ros2msg'}]}))
        async for frame in connection:
            seen.append(json.loads(frame))
            if len(seen) <= refusals:
                await connection.send(json.dumps(
                    {'op': 'status', 'level': 2, 'message': 'Unknown channel ID: 6'}))
                continue
            for stamp in range(WANTED_MESSAGES):
                await connection.send(struct.pack('<BIQ', 0x01, 7, stamp) + b'odom')

    server = await websockets.serve(handler, '127.0.0.1', 0, subprotocols=[SUBPROTOCOLS[0]])
    return server, server.sockets[0].getsockname()[1], seen


def test_the_client_subscribes_again_while_the_server_refuses_within_the_window():
    """Twelve refusals in a row (twice the six seen beside a `make demo`) are waited out; the
    data that follows is all received."""
    async def scenario():
        server, port, seen = await refusing_server(12)
        try:
            return await asyncio.wait_for(collect(port), CLIENT_TIMEOUT_S), seen
        finally:
            server.close()
            await server.wait_closed()

    (channel, received, _, _), seen = asyncio.run(scenario())
    assert channel['id'] == 6 and len(seen) == 13
    assert all(msg == {'op': 'subscribe', 'subscriptions': [{'id': 7, 'channelId': 6}]}
               for msg in seen)
    assert received == [(stamp, b'odom') for stamp in range(WANTED_MESSAGES)]


def test_the_client_gives_up_on_a_channel_the_server_never_records(monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], 'RESUBSCRIBE_WINDOW_S', 0.3)

    async def scenario():
        server, port, seen = await refusing_server(10**6)
        try:
            with pytest.raises(AssertionError, match='Unknown channel ID: 6'):
                await asyncio.wait_for(collect(port), CLIENT_TIMEOUT_S)
            return seen
        finally:
            server.close()
            await server.wait_closed()

    seen = asyncio.run(scenario())
    # Subscribes again at least once, and no faster than one per 50 ms pause: at most 8 in
    # 0.3 s (an unpaced client sends hundreds); fewer when the host is slow.
    assert 2 <= len(seen) <= 8
