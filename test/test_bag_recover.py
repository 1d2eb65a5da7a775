"""vr_uav_msgs_py.recover: a bag whose writer was killed, rebuilt from its whole chunks.

Unit: a BagWriter bag with small chunks, cut at chosen byte offsets (inside a chunk, right
after one, inside its message index, ...), metadata.yaml deleted; the recovered bag must
hold exactly the messages of the whole chunks (topics, schemas, QoS, log times and bytes),
read by the independent `rosbags` library. Process: a real recorder_node killed with SIGKILL
while messages stream in; the recovered bag is an exact prefix of what was published.
"""
import itertools
import os
from pathlib import Path
import signal
import struct
import subprocess
import sys
import time

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader, BagWriter
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.recover import main, recover_bag

CLOCK = '/clock'
ODOM = '/vr_uav/odom'
DESCRIPTION = '/vr_uav/description'
TYPES = {CLOCK: 'rosgraph_msgs/msg/Clock', ODOM: 'nav_msgs/msg/Odometry',
         DESCRIPTION: 'std_msgs/msg/String'}
TICKS = 200
CHUNK_BYTES = 2048  # bytes: a few messages per chunk
STEP_NS = 1_000  # log times strictly increase, so log-time order = write order
RECORD_HEAD = 9  # bytes: opcode (1) and length (8) of an MCAP record


def odom_msg(stamp_ns, k):
    return conv.odom_to_msg(stamp_ns, [float(k), 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0])


def mcap_file(bag_dir):
    return bag_dir / f'{bag_dir.name}_0.mcap'


@pytest.fixture(scope='module')
def source(tmp_path_factory):
    """(bag_dir, written [(topic, log ns, CDR bytes)] in write order, chunks, sizes).

    chunks: [(start, length (bytes), [indices into written])] in file order, from the MCAP
    summary's chunk indexes (a message belongs to the chunk whose time range holds it).
    sizes: size (bytes) of the .mcap on disk right after each write, the bag still open.
    Each message is serialized once (Fast-CDR may leave padding unwritten, so a second
    serialization can differ); a description is written every 7th tick.
    """
    bag_dir = tmp_path_factory.mktemp('recover') / 'source'
    written, sizes = [], []
    with BagWriter(bag_dir, chunk_size=CHUNK_BYTES) as bag:
        for topic, type_name in TYPES.items():
            bag.add_topic(topic, type_name)
        for k in range(TICKS):
            messages = [(CLOCK, conv.clock_to_msg(k * 10 * STEP_NS)),
                        (ODOM, odom_msg(k * 10 * STEP_NS, k))]
            if k % 7 == 0:
                messages.append((DESCRIPTION, conv.description_to_msg({'tick': k})))
            for offset, (topic, msg) in enumerate(messages):
                log_ns, data = (10 * k + offset) * STEP_NS, serialize_message(msg)
                bag.write(topic, data, log_ns)
                written.append((topic, log_ns, data))
                sizes.append(mcap_file(bag_dir).stat().st_size)
    with mcap_file(bag_dir).open('rb') as stream:
        indexes = make_reader(stream).get_summary().chunk_indexes
    chunks = [(index.chunk_start_offset, index.chunk_length,
               [i for i, (_, log_ns, _) in enumerate(written)
                if index.message_start_time <= log_ns <= index.message_end_time])
              for index in indexes]
    assert sorted(itertools.chain(*(members for *_, members in chunks))) == list(
        range(len(written)))
    return bag_dir, written, chunks, [index.message_index_length for index in indexes], sizes


def test_each_chunk_is_in_the_file_when_the_write_that_fills_it_returns(source):
    """After each write the file ends exactly after the last filled chunk's message indexes
    (before the first chunk: after the header); the open chunk exists only in memory."""
    _, written, chunks, index_lengths, sizes = source
    ends = {members[-1]: start + length + index_length  # the last chunk is closed by close()
            for (start, length, members), index_length in zip(chunks[:-1], index_lengths[:-1],
                                                              strict=True)}
    expected, end = [], chunks[0][0]
    for i in range(len(written)):
        end = ends.get(i, end)
        expected.append(end)
    assert len(chunks) > 30
    assert sizes == expected


def cut_copy(source_dir, tmp_path, size):
    """A copy of the source bag as a killed writer leaves it: the .mcap's first `size` bytes,
    no metadata.yaml."""
    bag_dir = tmp_path / 'killed'
    bag_dir.mkdir()
    mcap_file(bag_dir).write_bytes(mcap_file(source_dir).read_bytes()[:size])
    return bag_dir


def rosbags_view(bag_dir):
    """({topic: (type, schema text, offered QoS, count)}, [(topic, log ns, bytes)]) by rosbags."""
    with AnyReader([Path(bag_dir)]) as reader:
        connections = {c.topic: (c.msgtype, c.msgdef.data, c.ext.offered_qos_profiles,
                                 c.msgcount) for c in reader.connections}
        messages = [(c.topic, log_ns, bytes(raw)) for c, log_ns, raw in reader.messages()]
    return connections, messages


def per_topic(entries):
    counts = dict.fromkeys(TYPES, 0)
    for topic, *_ in entries:
        counts[topic] += 1
    return counts


# (name, chunk k, where the file ends relative to chunk k's record, whole chunks, cut record).
# Chunk k's record is followed by its message index records (one per topic in the chunk).
CUTS = [
    ('record_head', 5, lambda start, length: start + 4, 5, 'chunk'),
    ('chunk_head', 5, lambda start, length: start + RECORD_HEAD + 20, 5, 'chunk'),
    ('mid_chunk', 9, lambda start, length: start + length // 2, 9, 'chunk'),
    ('last_byte_missing', 9, lambda start, length: start + length - 1, 9, 'chunk'),
    ('right_after_chunk', 9, lambda start, length: start + length, 10, None),
    ('mid_message_index', 9, lambda start, length: start + length + 5, 10, 'message index'),
    ('last_chunk_cut', -1, lambda start, length: start + length - 1, -1, 'chunk'),
]


def expected_lost(chunk, size, written):
    """Messages of a cut chunk whose records lie whole before `size`, per topic.

    Replays the chunk's layout (MCAP spec): record head, 3 times and a CRC (28 bytes), the
    empty compression string (4), the records' length (8); then, after the schema and
    channel records of the first chunk, one message record per message: head, channel id,
    sequence, log and publish time (22 bytes), data.
    """
    start, length, members = chunk
    message_bytes = sum(RECORD_HEAD + 22 + len(written[i][2]) for i in members)
    end = start + length
    position = end - message_bytes  # the first message record of the chunk
    lost = {}
    for i in members:
        position += RECORD_HEAD + 22 + len(written[i][2])
        if position <= size and start + RECORD_HEAD + 40 <= size:
            lost[written[i][0]] = lost.get(written[i][0], 0) + 1
    return lost


@pytest.mark.parametrize('name, k, cut_at, whole, cut_record', CUTS, ids=[c[0] for c in CUTS])
def test_recovered_bag_holds_exactly_the_whole_chunks(source, tmp_path, name, k, cut_at, whole,
                                                      cut_record):
    source_dir, written, chunks, *_ = source
    assert len(chunks) > 30  # many chunks, several messages each
    whole = whole % len(chunks) if whole < 0 else whole
    start, length, _ = chunks[k]
    size = cut_at(start, length)
    bag_dir = cut_copy(source_dir, tmp_path, size)
    out_dir = tmp_path / 'recovered'

    result = recover_bag(bag_dir, out_dir)

    kept = [written[i] for *_, members in chunks[:whole] for i in members]
    assert 0 < len(kept) < len(written)
    assert result.chunks == whole
    assert result.counts == per_topic(kept)
    assert (result.cut, result.damaged, result.closed) == (cut_record, None, False)
    lost = expected_lost(chunks[k], size, written) if cut_record == 'chunk' else {}
    assert result.lost == lost
    if name == 'last_byte_missing':  # every message but the last of chunk k is whole
        assert sum(lost.values()) == len(chunks[k][2]) - 1 > 0
    # Kept: up to the cut chunk, or up to the end of the last whole chunk's record.
    assert result.kept_bytes == (start if cut_record == 'chunk' else start + length)
    assert result.file_bytes == size
    # The independent reader: same types, schemas and QoS, and exactly the kept messages.
    source_connections, _ = rosbags_view(source_dir)
    connections, messages = rosbags_view(out_dir)
    assert messages == kept  # topic, log time and bytes; in order; nothing invented
    assert connections == {topic: (*source_connections[topic][:3], count)
                           for topic, count in per_topic(kept).items()}
    assert BagReader(out_dir).message_counts == per_topic(kept)
    assert [path.name for path in bag_dir.iterdir()] == ['killed_0.mcap']  # source untouched


def test_a_whole_bag_without_metadata_is_copied_whole(source, tmp_path):
    source_dir, written, chunks, *_ = source
    bag_dir = cut_copy(source_dir, tmp_path, mcap_file(source_dir).stat().st_size)
    result = recover_bag(bag_dir, tmp_path / 'recovered')
    assert (result.closed, result.cut, result.lost, result.chunks) == (True, None, {},
                                                                       len(chunks))
    assert rosbags_view(tmp_path / 'recovered')[1] == written


def test_a_chunk_failing_its_crc_ends_the_recovery(source, tmp_path):
    source_dir, written, chunks, *_ = source
    data = bytearray(mcap_file(source_dir).read_bytes())
    start, length, _ = chunks[12]
    data[start + length - 3] ^= 0xFF  # inside the chunk's last message
    bag_dir = tmp_path / 'killed'
    bag_dir.mkdir()
    mcap_file(bag_dir).write_bytes(bytes(data))
    result = recover_bag(bag_dir, tmp_path / 'recovered')
    kept = [written[i] for *_, members in chunks[:12] for i in members]
    assert (result.chunks, result.damaged, result.lost, result.closed) == (12, 'chunk', None,
                                                                           False)
    assert result.kept_bytes == start
    assert rosbags_view(tmp_path / 'recovered')[1] == kept


def test_an_existing_output_folder_is_refused(source, tmp_path):
    source_dir, _, chunks, *_ = source
    bag_dir = cut_copy(source_dir, tmp_path, chunks[3][0])
    out_dir = tmp_path / 'out'
    out_dir.mkdir()
    (out_dir / 'keep.txt').write_text('earlier recovery')
    with pytest.raises(MsgsError) as error:
        recover_bag(bag_dir, out_dir)
    assert str(error.value) == (f'{out_dir} already exists; recovery writes a new bag folder '
                                'and refuses to overwrite anything')
    assert [path.name for path in out_dir.iterdir()] == ['keep.txt']


@pytest.mark.parametrize('size, complaint', [
    (5, 'is not an MCAP file (it lacks the MCAP magic bytes)'),
    (12, 'ends before its first record is whole; there is nothing to recover'),
    ('first chunk', 'holds no whole chunk ({size} bytes); there is nothing to recover'),
], ids=['no_magic', 'cut_header', 'cut_first_chunk'])
def test_a_file_without_a_whole_chunk_is_refused(source, tmp_path, size, complaint):
    source_dir, _, chunks, *_ = source
    if size == 'first chunk':
        size = chunks[0][0] + chunks[0][1] - 1
    bag_dir = cut_copy(source_dir, tmp_path, size)
    with pytest.raises(MsgsError) as error:
        recover_bag(bag_dir, tmp_path / 'out')
    assert str(error.value) == f'{mcap_file(bag_dir)} ' + complaint.format(size=size)
    assert not (tmp_path / 'out').exists()


def test_command_prints_counts_and_exits_2_on_a_bag_error(source, tmp_path, capsys):
    source_dir, written, chunks, *_ = source
    start, length, members = chunks[9]
    bag_dir = cut_copy(source_dir, tmp_path, start + length - 1)
    out_dir = tmp_path / 'recovered'
    assert main([str(bag_dir), str(out_dir)]) == 0
    kept = per_topic(written[i] for *_, chunk in chunks[:9] for i in chunk)
    lost = expected_lost(chunks[9], start + length - 1, written)
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        f'{topic}: {kept[topic]} recovered, {lost.get(topic, 0)} lost in the truncated tail'
        for topic in TYPES] + [
        f'{sum(kept.values())} messages of 9 whole chunks of {bag_dir} written to {out_dir}; '
        f'the file ends inside a chunk record at byte {start}, whose {length - 1} bytes were '
        'dropped']
    assert main([str(bag_dir), str(out_dir)]) == 2
    assert capsys.readouterr().err == (
        f'vr_uav_bag_recover: {out_dir} already exists; recovery writes a new bag folder and '
        'refuses to overwrite anything\n')


# A real recorder process, killed with SIGKILL while a stamped stream comes in.

CONFIG = Path(__file__).resolve().parents[1] / 'config'
NAMESPACE = '/vr_uav'
RECORDER_CHUNK_BYTES = 4096  # bytes: about five Odometry messages per chunk
STREAM = 3000  # messages published, unpaced
# The lockstep profile with a history deep enough that no message published can be dropped
# before the recorder has it (the recorder's reader keeps 10,000).
STREAM_QOS = QoSProfile(depth=STREAM, reliability=topics.LOCKSTEP_QOS.reliability,
                        durability=topics.LOCKSTEP_QOS.durability)
KILL_AFTER_BYTES = 60 * RECORDER_CHUNK_BYTES  # file size at which the recorder is killed
TICK_NS = 4_000_000
MATCH_TIMEOUT_S = 15.0
ACK_TIMEOUT = Duration(seconds=10)
EXIT_TIMEOUT_S = 15.0


def recorder_command(bag_dir, chunk_size_bytes):
    return [sys.executable, '-m', 'vr_uav_msgs_py.recorder_node', '--ros-args',
            '--params-file', str(CONFIG / 'vr_uav.yaml'),
            '--params-file', str(CONFIG / 'scenarios' / 'paper_6_3.yaml'),
            '-p', f'bag_path:={bag_dir}', '-p', f'chunk_size_bytes:={chunk_size_bytes}',
            '-r', f'__ns:={NAMESPACE}']


def test_recorder_refuses_a_chunk_size_out_of_range(child_env, tmp_path):
    bag_dir = tmp_path / 'bag'
    result = subprocess.run(recorder_command(bag_dir, 1000), env=child_env,
                            capture_output=True, text=True, timeout=EXIT_TIMEOUT_S, check=False)
    assert result.returncode == 2
    assert result.stderr.startswith("parameter 'chunk_size_bytes' is invalid (")
    assert 'Min: 1024, Max: 67108864, value: 1000' in result.stderr
    assert not bag_dir.exists()


@pytest.fixture
def recorder(child_env, tmp_path):
    """A recorder_node process with small chunks into tmp_path/bag; killed at the end."""
    bag_dir = tmp_path / 'bag'
    process = subprocess.Popen(recorder_command(bag_dir, RECORDER_CHUNK_BYTES), env=child_env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield process, bag_dir
    if process.poll() is None:
        process.kill()
    process.communicate()


def odom_stamp_ns(cdr):
    return conv.stamp_from_msg(deserialize_message(cdr, Odometry).header)


def stream_until_killed(context, process, bag_dir):
    """Publish STREAM stamped odometry messages unpaced, wait until the .mcap has passed
    KILL_AFTER_BYTES, then SIGKILL the recorder while it is still writing the backlog.
    Returns the CDR bytes published after the handshake probe, in order."""
    node = rclpy.create_node('recover_test_source', namespace=NAMESPACE, context=context)
    try:
        publisher = node.create_publisher(Odometry, ODOM, STREAM_QOS)
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while publisher.get_subscription_count() < 1:
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, 'the recorder did not subscribe in time'
            time.sleep(0.02)
        publisher.publish(serialize_message(odom_msg(0, -1)))  # probe: may or may not be kept
        assert publisher.wait_for_all_acked(ACK_TIMEOUT)
        published = [serialize_message(odom_msg(k * TICK_NS, k)) for k in range(1, STREAM + 1)]
        for cdr in published:
            publisher.publish(cdr)
        path = mcap_file(bag_dir)
        deadline = time.monotonic() + EXIT_TIMEOUT_S
        while path.stat().st_size < KILL_AFTER_BYTES:
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, f'{path} stays at {path.stat().st_size} bytes'
            time.sleep(0.005)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=EXIT_TIMEOUT_S)
        return published
    finally:
        node.destroy_node()


def whole_chunk_counts(path):
    """Messages per channel topic in the whole chunks of a cut .mcap, by mcap's StreamReader
    (reading stops at the cut record)."""
    counts, channels = {}, {}
    with path.open('rb') as stream:
        records = StreamReader(stream, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, struct.error):  # the cut record at the end (EndOfFile, ...)
                break
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topic = channels[record.channel_id]
                counts[topic] = counts.get(topic, 0) + 1
    return counts


def test_sigkilled_recorder_leaves_whole_chunks_that_recover_to_a_published_prefix(
        context, recorder, tmp_path):
    process, bag_dir = recorder
    published = stream_until_killed(context, process, bag_dir)
    assert process.returncode == -signal.SIGKILL
    assert [path.name for path in bag_dir.iterdir()] == ['bag_0.mcap']  # no metadata.yaml
    with pytest.raises(MsgsError):
        BagReader(bag_dir)
    on_disk = whole_chunk_counts(mcap_file(bag_dir))

    out_dir = tmp_path / 'recovered'
    command = Path(sys.prefix) / 'bin' / 'vr_uav_bag_recover'
    result = subprocess.run([str(command), str(bag_dir), str(out_dir)], capture_output=True,
                            text=True, timeout=EXIT_TIMEOUT_S, check=False)
    assert result.returncode == 0, result.stderr

    with AnyReader([out_dir]) as reader:
        odoms = [bytes(raw) for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == ODOM])]
        log_times = [log_ns for c, log_ns, _ in reader.messages(
            [c for c in reader.connections if c.topic == ODOM])]
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {topic: on_disk.get(topic, 0) for topic in counts}  # every whole chunk
    assert counts[ODOM] >= 40  # several chunks of about five messages
    if odom_stamp_ns(odoms[0]) == 0:  # the handshake probe
        odoms, log_times = odoms[1:], log_times[1:]
    assert odoms == published[:len(odoms)]  # an exact prefix, bytes as published
    assert log_times == [k * TICK_NS for k in range(1, len(odoms) + 1)]
    odom_line = next(line for line in result.stdout.splitlines() if line.startswith(ODOM))
    assert odom_line.startswith(f'{ODOM}: {counts[ODOM]} recovered, ')
