"""vr_uav_msgs_py.bag: rosbag2 MCAP bags, checked by our reader, the mcap library and rosbags."""
from pathlib import Path
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader as RosbagsReader
import yaml

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader, BagWriter
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.msg_definitions import message_definition

TICK_NS = 4_000_000  # 250 Hz
TICKS = 60
ODOM = '/vr_uav/odom'
ACTUATORS = '/vr_uav/actuator_state'
REFERENCE = '/vr_uav/reference'
WRENCH = '/vr_uav/wrench_cmd'
DESCRIPTION = '/vr_uav/description'
TYPES = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    ODOM: 'nav_msgs/msg/Odometry',
    ACTUATORS: 'sensor_msgs/msg/JointState',
    REFERENCE: 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    WRENCH: 'geometry_msgs/msg/WrenchStamped',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    DESCRIPTION: 'std_msgs/msg/String',
}
ODOM_DEPENDENCIES = [
    'geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose', 'geometry_msgs/Point',
    'geometry_msgs/Quaternion', 'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
    'geometry_msgs/Vector3', 'std_msgs/Header', 'builtin_interfaces/Time']
DESCRIPTION_DATA = {'controller': 'arcfc', 'control_rate_hz': 250.0}


def odom_position(k):
    return np.array([0.01 * k, -0.02 * k, 1.0 + 0.5 * k])


def tick_messages(k):
    """(topic, msg) of tick k, as the lockstep graph publishes them."""
    stamp = k * TICK_NS
    rotor = np.full(4, 1.0 + k)
    diagnostics = DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.OK, name='plant', values=[KeyValue(key='tick', value=str(k))])])
    diagnostics.header.stamp = conv.stamp_to_msg(stamp)
    return [
        ('/clock', conv.clock_to_msg(stamp)),
        (ODOM, conv.odom_to_msg(stamp, odom_position(k), [1, 0, 0, 0], [k, 0, 0], [0, 0, k])),
        (REFERENCE, conv.reference_to_msg(stamp, [0, 0, 1], [1, 0, 0, 0], [0, 0, 0],
                                          [0, 0, 0.1 * k], [0, 0, 0], [0, 0, 0])),
        (ACTUATORS, conv.actuators_to_msg(stamp, 2 * rotor, 0.01 * rotor, -0.01 * rotor,
                                          100 * rotor)),
        (WRENCH, conv.wrench_to_msg(stamp, [0, 0, 9.81 + k], [0.1, 0, 0], 'base_link')),
        ('/diagnostics', diagnostics),
    ]


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A bag of ticks 1..TICKS plus a latched description written last at time 0.

    Returns (bag_dir, written) with written = [(topic, log_time_ns, cdr bytes)] in write order.
    Fast-CDR leaves alignment padding unwritten, so serializing one message twice can give
    different bytes: each message is serialized once and written with write(), except the
    padding-free Clock and String, which go through write_msg() and its topic auto-add.
    """
    bag_dir = tmp_path_factory.mktemp('bags') / 'run'
    written = []
    with BagWriter(bag_dir, chunk_size=4096) as bag:
        for topic in (ODOM, REFERENCE, ACTUATORS, WRENCH, '/diagnostics'):
            bag.add_topic(topic, TYPES[topic])
        for k in range(1, TICKS + 1):
            for topic, msg in tick_messages(k):
                data = serialize_message(msg)
                if topic == '/clock':
                    bag.write_msg(topic, msg, k * TICK_NS)
                else:
                    bag.write(topic, data, k * TICK_NS)
                written.append((topic, k * TICK_NS, data))
        description = conv.description_to_msg(DESCRIPTION_DATA)
        bag.write_msg(DESCRIPTION, description, 0)
        written.append((DESCRIPTION, 0, serialize_message(description)))
    return bag_dir, written


def mcap_path(bag_dir):
    return bag_dir / f'{bag_dir.name}_0.mcap'


def test_our_reader_returns_every_message_in_log_time_order(recorded):
    bag_dir, written = recorded
    reader = BagReader(bag_dir)
    assert reader.topics == TYPES
    assert reader.message_counts == {topic: TICKS for topic in TYPES} | {DESCRIPTION: 1}
    expected = sorted(written, key=lambda item: item[1])  # stable: ties keep write order
    assert list(reader.raw_messages()) == expected
    clock_times = [time for _, time, _ in reader.raw_messages('/clock')]
    assert clock_times == [k * TICK_NS for k in range(1, TICKS + 1)]


def test_our_reader_deserializes(recorded):
    bag_dir, _ = recorded
    odoms = list(BagReader(bag_dir).messages([ODOM]))
    assert len(odoms) == TICKS
    topic, log_time, msg = odoms[7]  # tick 8
    stamp, position, *_ = conv.odom_from_msg(msg)
    assert (topic, log_time, stamp) == (ODOM, 8 * TICK_NS, 8 * TICK_NS)
    np.testing.assert_array_equal(position, odom_position(8))
    (_, _, description), = BagReader(bag_dir).messages(DESCRIPTION)
    assert conv.description_from_msg(description) == DESCRIPTION_DATA


def test_unknown_topic_filter_is_an_error(recorded):
    with pytest.raises(MsgsError, match="topic '/vr_uav/odm' is not in bag"):
        list(BagReader(recorded[0]).raw_messages(['/vr_uav/odm']))


def test_rosbags_reads_the_same_bag(recorded):
    bag_dir, written = recorded
    with AnyReader([bag_dir]) as reader:  # also checks each RIHS01 hash against the schema
        assert {c.topic: c.msgtype for c in reader.connections} == TYPES
        assert {c.topic: c.msgcount for c in reader.connections} == (
            BagReader(bag_dir).message_counts)
        assert all(c.digest.startswith('RIHS01_') for c in reader.connections)
        odoms = [(time, reader.deserialize(raw, c.msgtype))
                 for c, time, raw in reader.messages([c for c in reader.connections
                                                      if c.topic == ODOM])]
        joints = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == ACTUATORS])]
        references = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == REFERENCE])]
    time, odom = odoms[9]  # tick 10
    point = odom.pose.pose.position
    assert time == 10 * TICK_NS
    assert (point.x, point.y, point.z) == tuple(odom_position(10))
    assert (odom.header.frame_id, odom.child_frame_id) == ('world', 'base_link')
    assert list(joints[3].name) == topics.JOINT_NAMES
    assert list(joints[3].effort[:4]) == [2.0 * (1 + 4)] * 4
    assert references[5].points[0].velocities[0].angular.z == 0.1 * 6
    assert len(written) == sum(1 for _ in BagReader(bag_dir).raw_messages())


def test_rosbags_reads_metadata_and_qos(recorded):
    bag_dir, written = recorded
    with RosbagsReader(bag_dir) as reader:
        assert reader.message_count == len(written)
        assert reader.start_time == 0
        assert reader.end_time == TICKS * TICK_NS + 1  # rosbags: one past the last
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert qos[DESCRIPTION].durability == QosDurability.TRANSIENT_LOCAL
    assert (qos[ODOM].depth, qos[ODOM].durability) == (1000, QosDurability.VOLATILE)


def test_metadata_yaml_has_the_jazzy_field_set(recorded):
    bag_dir, written = recorded
    document = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    info = document['rosbag2_bagfile_information']
    assert list(info) == [
        'version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
        'topics_with_message_count', 'compression_format', 'compression_mode',
        'relative_file_paths', 'files', 'custom_data', 'ros_distro']
    assert (info['version'], info['storage_identifier'], info['ros_distro']) == (
        9, 'mcap', 'jazzy')
    assert info['duration'] == {'nanoseconds': TICKS * TICK_NS}
    assert info['starting_time'] == {'nanoseconds_since_epoch': 0}
    assert info['message_count'] == len(written)
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['files'] == [{'path': 'run_0.mcap', 'starting_time': info['starting_time'],
                              'duration': info['duration'], 'message_count': len(written)}]
    odom, = [t for t in info['topics_with_message_count'] if t['topic_metadata']['name'] == ODOM]
    assert odom['message_count'] == TICKS
    meta = odom['topic_metadata']
    assert list(meta) == ['name', 'type', 'serialization_format', 'offered_qos_profiles',
                          'type_description_hash']
    assert meta['offered_qos_profiles'] == [{
        'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable',
        'durability': 'volatile', 'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'system_default',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False}]


def test_mcap_records_follow_rosbag2(recorded):
    bag_dir, written = recorded
    with mcap_path(bag_dir).open('rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        rosbag2_record, = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        messages = list(reader.iter_messages(log_time_order=False))
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
    for channel in summary.channels.values():
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['reliability'] == (
            'reliable')
    assert all(m.log_time == m.publish_time for _, _, m in messages)
    assert [m.data for _, _, m in messages] == [data for _, _, data in written]
    serialized = yaml.safe_load(rosbag2_record.metadata['serialized_metadata'])
    assert serialized['message_count'] == len(written)


def test_every_schema_embeds_its_dependencies(recorded):
    with mcap_path(recorded[0]).open('rb') as stream:
        schemas = {s.name: s.data.decode() for s in make_reader(stream).get_summary()
                   .schemas.values()}
    assert set(schemas) == set(TYPES.values())
    odom = schemas['nav_msgs/msg/Odometry']
    # rosbag2 order: sorted dependencies, depth first, each type once.
    assert [line[5:] for line in odom.splitlines() if line.startswith('MSG: ')] == (
        ODOM_DEPENDENCIES)
    trajectory = schemas['trajectory_msgs/msg/MultiDOFJointTrajectory']
    for dependency in ['std_msgs/Header', 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
                       'geometry_msgs/Transform', 'geometry_msgs/Twist',
                       'builtin_interfaces/Duration', 'builtin_interfaces/Time']:
        assert trajectory.count(f'MSG: {dependency}\n') == 1
    assert 'MSG: diagnostic_msgs/KeyValue\n' in schemas['diagnostic_msgs/msg/DiagnosticArray']
    assert 'MSG: ' not in schemas['std_msgs/msg/String']


def test_schema_text_is_byte_exact_rosbag2_format():
    share = Path(sys.prefix, 'share')
    header = (share / 'std_msgs/msg/Header.msg').read_text()
    time = (share / 'builtin_interfaces/msg/Time.msg').read_text()
    assert message_definition('std_msgs/msg/Header') == (
        header + '\n' + '=' * 80 + '\n' + 'MSG: builtin_interfaces/Time\n' + time)


def assert_one_sentence(error, path):
    text = str(error.value)
    assert str(path) in text and '\n' not in text, text


def test_writer_refuses_an_existing_folder(tmp_path):
    bag_dir = tmp_path / 'old'
    bag_dir.mkdir()
    (bag_dir / 'keep.txt').write_text('recorded')
    with pytest.raises(MsgsError, match='already exists; refusing to overwrite') as error:
        BagWriter(bag_dir)
    assert_one_sentence(error, bag_dir)
    assert [p.name for p in bag_dir.iterdir()] == ['keep.txt']


def test_writer_rejects_misuse_and_closes_once(tmp_path):
    bag = BagWriter(tmp_path / 'b')
    bag.add_topic(ODOM, TYPES[ODOM])
    with pytest.raises(MsgsError, match="topic '/clock' was not added"):
        bag.write('/clock', b'\0\1\0\0', 0)
    with pytest.raises(MsgsError, match="already in .* as 'nav_msgs/msg/Odometry'"):
        bag.add_topic(ODOM, TYPES['/clock'])
    with pytest.raises(MsgsError, match='negative'):
        bag.write_msg(ODOM, conv.odom_to_msg(0, [0] * 3, [1, 0, 0, 0], [0] * 3, [0] * 3), -1)
    bag.close()
    bag.close()
    with pytest.raises(MsgsError, match='already closed'):
        bag.write_msg(ODOM, conv.odom_to_msg(0, [0] * 3, [1, 0, 0, 0], [0] * 3, [0] * 3), 0)
    reader = BagReader(tmp_path / 'b')
    assert (reader.topics, reader.message_counts) == ({ODOM: TYPES[ODOM]}, {ODOM: 0})


def test_reader_rejects_a_missing_or_non_bag_folder(tmp_path):
    with pytest.raises(MsgsError, match='does not exist') as error:
        BagReader(tmp_path / 'absent')
    assert_one_sentence(error, tmp_path / 'absent')
    with pytest.raises(MsgsError, match='is missing') as error:
        BagReader(tmp_path)
    assert_one_sentence(error, tmp_path / 'metadata.yaml')
    (tmp_path / 'metadata.yaml').write_text('key: [unclosed\n')
    with pytest.raises(MsgsError, match='not readable YAML') as error:
        BagReader(tmp_path)
    assert_one_sentence(error, tmp_path / 'metadata.yaml')


@pytest.mark.parametrize(('damage', 'complaint'), [
    (lambda data: data[:len(data) // 2], 'truncated or corrupt'),
    (lambda data: data[:-3], 'truncated or corrupt'),
    (lambda data: b'PK\3\4 not an mcap at all' * 40, 'is not an MCAP file'),
    (lambda data: b'', 'truncated or corrupt'),
])
def test_reader_rejects_a_damaged_mcap(recorded, tmp_path, damage, complaint):
    bag_dir = tmp_path / 'run'
    bag_dir.mkdir()
    (bag_dir / 'metadata.yaml').write_bytes((recorded[0] / 'metadata.yaml').read_bytes())
    mcap_path(bag_dir).write_bytes(damage(mcap_path(recorded[0]).read_bytes()))
    with pytest.raises(MsgsError, match=complaint) as error:
        BagReader(bag_dir)
    assert_one_sentence(error, mcap_path(bag_dir))


def test_reader_rejects_a_missing_mcap_and_a_foreign_profile(tmp_path):
    bag_dir = tmp_path / 'plain'
    BagWriter(bag_dir).close()
    mcap_file = mcap_path(bag_dir)
    mcap_file.unlink()
    with pytest.raises(MsgsError, match='listed in metadata.yaml but missing') as error:
        BagReader(bag_dir)
    assert_one_sentence(error, mcap_file)
    with mcap_file.open('wb') as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile='ros1', library='test')
        writer.finish()
    with pytest.raises(MsgsError, match="profile 'ros1', not 'ros2'") as error:
        BagReader(bag_dir)
    assert_one_sentence(error, mcap_file)


def test_reader_rejects_metadata_that_disagrees_with_the_mcap(recorded, tmp_path):
    bag_dir = tmp_path / 'run'
    bag_dir.mkdir()
    metadata = (recorded[0] / 'metadata.yaml').read_text()
    count = len(recorded[1])
    (bag_dir / 'metadata.yaml').write_text(
        metadata.replace(f'message_count: {count}\n  topics', 'message_count: 3\n  topics'))
    mcap_path(bag_dir).write_bytes(mcap_path(recorded[0]).read_bytes())
    with pytest.raises(MsgsError, match=f'lists 3 messages but .* hold {count}') as error:
        BagReader(bag_dir)
    assert_one_sentence(error, bag_dir / 'metadata.yaml')


def test_reader_detects_a_damaged_message_payload(recorded, tmp_path):
    bag_dir = tmp_path / 'run'
    bag_dir.mkdir()
    (bag_dir / 'metadata.yaml').write_bytes((recorded[0] / 'metadata.yaml').read_bytes())
    data = mcap_path(recorded[0]).read_bytes()
    at = data.index(b'arcfc')  # inside the description message, so inside a chunk
    mcap_path(bag_dir).write_bytes(data[:at] + b'ARCFC' + data[at + 5:])
    reader = BagReader(bag_dir)  # the summary is intact
    with pytest.raises(MsgsError, match='is corrupt: reading its messages failed') as error:
        list(reader.raw_messages())
    assert_one_sentence(error, mcap_path(bag_dir))
