"""rosbag2 (Jazzy) bags in MCAP storage: a folder with metadata.yaml and `<folder>_0.mcap`.

What rosbag2's MCAP plugin writes, so `ros2 bag`, the `rosbags` library and Foxglove read it:
MCAP profile 'ros2'; one schema per type, encoding 'ros2msg', holding the full .msg text with
its dependencies as rosbag2_cpp's LocalMessageDefinitionSource builds it; channels with
message encoding 'cdr' and metadata 'offered_qos_profiles' (YAML) and 'topic_type_hash'
(RIHS01); a 'rosbag2' metadata record; log time = publish time = sim time (ns).
"""
from dataclasses import dataclass
import heapq
import itertools
import os
from pathlib import Path
import struct

import mcap
from mcap.exceptions import InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
import yaml

from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.msg_definitions import message_class, message_definition, type_hash
from vr_uav_msgs_py.topics import qos_for
from vr_uav_msgs_py.topics import type_name as class_type_name

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = f'vr_uav_msgs_py.bag (mcap-python {mcap.__version__})'
NS_PER_S = 1_000_000_000

# What the mcap library raises on damaged files; a corrupt length field can even ask for an
# absurd allocation (MemoryError).
_DAMAGED = (McapError, ValueError, EOFError, KeyError, struct.error, MemoryError)


def _duration(duration):
    sec, nsec = divmod(duration.nanoseconds, NS_PER_S)
    return {'sec': sec, 'nsec': nsec}


def qos_to_dict(profile: QoSProfile):
    """One offered QoS profile as rosbag2 metadata version 9 spells it (rmw policy strings)."""
    return {
        'history': profile.history.name.lower(),
        'depth': profile.depth,
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration(profile.deadline),
        'lifespan': _duration(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': profile.avoid_ros_namespace_conventions,
    }


class _Dumper(yaml.SafeDumper):
    """Block-style YAML without anchors/aliases, as yaml-cpp writes it for rosbag2."""

    def ignore_aliases(self, data):
        return True


def _dump(data):
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


@dataclass(slots=True)
class _Topic:
    """Book-keeping of one written topic; qos holds qos_to_dict dicts."""

    name: str
    channel_id: int
    type_name: str
    qos: list
    type_hash: str
    count: int = 0

    def info(self):
        """This topic's entry of topics_with_message_count."""
        return {
            'topic_metadata': {
                'name': self.name,
                'type': self.type_name,
                'serialization_format': MESSAGE_ENCODING,
                'offered_qos_profiles': self.qos,
                'type_description_hash': self.type_hash,
            },
            'message_count': self.count,
        }


def _profiles(topic, qos):
    """qos_to_dict list of None (this project's profile for topic), a profile or profiles.

    A profile may also be a qos_to_dict mapping already (as read back from a bag).
    """
    if qos is None:
        qos = qos_for(topic)
    if isinstance(qos, QoSProfile | dict):
        qos = [qos]
    return [dict(profile) if isinstance(profile, dict) else qos_to_dict(profile)
            for profile in qos]


class _WriteThrough:
    """Unbuffered binary file for the mcap Writer: each write() is in the OS when it returns.

    With chunking on, the Writer writes only when a chunk fills (the chunk record, then its
    message indexes), so every completed chunk reaches the file as it completes: a process
    killed by SIGKILL loses at most the chunk still open in memory. (Not an fsync: a power
    cut may lose what the OS had not put on the disk yet.) Not a RawIOBase on purpose, so
    the Writer does not wrap it in a BufferedWriter.
    """

    def __init__(self, path):
        self._file = open(path, 'wb', buffering=0)

    def write(self, data):
        view = memoryview(data)
        while view:
            view = view[self._file.write(view):]
        return len(data)

    def tell(self):
        return self._file.tell()

    def flush(self):
        """Nothing is buffered here."""

    def close(self):
        self._file.close()


class BagWriter:
    """Writes one rosbag2 MCAP bag; use as a context manager or call close().

    Topics are absolute names ('/vr_uav/odom'); log times are sim time in integer ns and may
    go back and forth between topics. Messages are stored as given (CDR bytes). Not
    thread-safe: call it from one thread (or behind one lock).

    chunk_size: bytes of records after which a chunk is closed and written to the file
    (unbuffered, so the file holds every completed chunk even if the process is killed;
    vr_uav_msgs_py.recover rebuilds a bag from them).
    """

    def __init__(self, bag_dir, *, chunk_size=1 << 20):
        self._dir = Path(bag_dir)
        try:
            self._dir.mkdir(parents=True)
        except FileExistsError:
            raise MsgsError(f'bag folder {self._dir} already exists; refusing to overwrite a '
                            'recorded bag') from None
        self._file_name = f'{self._dir.name}_0.mcap'
        self._stream = _WriteThrough(self._dir / self._file_name)
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schema_ids = {}
        self._topics = {}
        self._first_ns = None
        self._last_ns = None
        self._closed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def add_topic(self, name, type_name, qos=None, *, definition=None, hash_string=None):
        """Declare topic `name` of 'pkg/msg/Type' offered with `qos` (a QoSProfile, a list of
        them, or None for this project's profile of that topic). Re-adding is a no-op.

        definition (bytes, the 'ros2msg' schema) and hash_string (RIHS01) default to what the
        installed .msg gives; pass them to copy a topic of another bag as it was recorded.
        qos may then also be that bag's list of qos_to_dict mappings.
        """
        self._check_open()
        known = self._topics.get(name)
        if known is not None:
            if known.type_name != type_name:
                raise MsgsError(f"topic '{name}' is already in {self._dir} as "
                                f"'{known.type_name}', not '{type_name}'")
            return
        profiles = _profiles(name, qos)
        if definition is None:
            definition = message_definition(type_name).encode()
        if hash_string is None:
            hash_string = type_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=MESSAGE_ENCODING,
            schema_id=self._schema_id(type_name, bytes(definition)),
            metadata={'offered_qos_profiles': _dump(profiles), 'topic_type_hash': hash_string})
        self._topics[name] = _Topic(name, channel_id, type_name, profiles, hash_string)

    def _schema_id(self, msg_type, definition):
        key = (msg_type, definition)
        if key not in self._schema_ids:
            self._schema_ids[key] = self._writer.register_schema(
                name=msg_type, encoding=SCHEMA_ENCODING, data=definition)
        return self._schema_ids[key]

    def write(self, topic, serialized, log_time_ns):
        """Store CDR bytes of an added topic at log_time_ns (= publish time, sim ns, >= 0)."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise MsgsError(f"topic '{topic}' was not added to {self._dir}; call add_topic first")
        if log_time_ns < 0:
            raise MsgsError(f"log time {log_time_ns} ns of topic '{topic}' is negative")
        self._writer.add_message(entry.channel_id, log_time_ns, serialized, log_time_ns)
        entry.count += 1
        if self._first_ns is None:
            self._first_ns = self._last_ns = log_time_ns
        else:
            self._first_ns = min(self._first_ns, log_time_ns)
            self._last_ns = max(self._last_ns, log_time_ns)

    def write_msg(self, topic, msg, log_time_ns):
        """Serialize an rclpy message and write it; an unknown topic is added with its type."""
        if topic not in self._topics:
            self.add_topic(topic, class_type_name(type(msg)))
        self.write(topic, serialize_message(msg), log_time_ns)

    def close(self):
        """Finish the MCAP (summary, indexes) and write metadata.yaml; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        metadata = self._metadata()
        self._writer.add_metadata('rosbag2', {'serialized_metadata': _dump(metadata)})
        self._writer.finish()
        self._stream.close()
        temporary = self._dir / f'{METADATA_FILE}.tmp'
        temporary.write_text(_dump({'rosbag2_bagfile_information': metadata}), encoding='utf-8')
        os.replace(temporary, self._dir / METADATA_FILE)

    def _check_open(self):
        if self._closed:
            raise MsgsError(f'bag {self._dir} is already closed')

    def _metadata(self):
        """rosbag2_bagfile_information (version 9) of what was written; times in ns."""
        start = self._first_ns or 0
        duration = {'nanoseconds': (self._last_ns or 0) - start}
        starting_time = {'nanoseconds_since_epoch': start}
        count = sum(entry.count for entry in self._topics.values())
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': duration,
            'starting_time': starting_time,
            'message_count': count,
            'topics_with_message_count': [entry.info() for entry in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self._file_name],
            'files': [{'path': self._file_name, 'starting_time': starting_time,
                       'duration': duration, 'message_count': count}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }


def _required(info, key, path):
    if key not in info:
        raise MsgsError(f"{path} has no '{key}' entry")
    return info[key]


def _read_metadata(bag_dir):
    """The rosbag2_bagfile_information mapping of bag_dir/metadata.yaml, checked for MCAP."""
    if not bag_dir.is_dir():
        raise MsgsError(f'bag folder {bag_dir} does not exist')
    path = bag_dir / METADATA_FILE
    try:
        document = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise MsgsError(f'{path} is missing, so {bag_dir} is not a rosbag2 bag') from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise MsgsError(f'{path} is not readable YAML ({type(err).__name__})') from None
    if not isinstance(document, dict) or not isinstance(
            document.get('rosbag2_bagfile_information'), dict):
        raise MsgsError(f"{path} has no 'rosbag2_bagfile_information' mapping")
    info = document['rosbag2_bagfile_information']
    storage = _required(info, 'storage_identifier', path)
    if storage != 'mcap':
        raise MsgsError(f"{path} names storage '{storage}'; only 'mcap' bags are supported")
    return info, path


def _read_summary(path):
    """Summary section of one MCAP file of the bag, checked for profile and encoding."""
    try:
        with path.open('rb') as stream:
            reader = make_reader(stream)
            profile = reader.get_header().profile
            summary = reader.get_summary()
    except FileNotFoundError:
        raise MsgsError(f'{path} is listed in {METADATA_FILE} but missing') from None
    except OSError as err:
        raise MsgsError(f'{path} cannot be read ({err.strerror})') from None
    except InvalidMagic:
        raise MsgsError(f'{path} is not an MCAP file (it lacks the MCAP magic bytes)') from None
    except _DAMAGED:
        raise MsgsError(f'{path} is truncated or corrupt: its MCAP footer and summary cannot '
                        'be read') from None
    if profile != PROFILE:
        raise MsgsError(f"{path} has MCAP profile '{profile}', not '{PROFILE}'")
    if summary is None or summary.statistics is None:
        raise MsgsError(f'{path} has no summary statistics; it was not closed properly')
    for channel in summary.channels.values():
        if channel.message_encoding != MESSAGE_ENCODING:
            raise MsgsError(f"{path} stores topic '{channel.topic}' as "
                            f"'{channel.message_encoding}', not '{MESSAGE_ENCODING}'")
    return summary


class BagReader:
    """Reads a rosbag2 MCAP bag folder, validated on construction.

    `topics` maps each topic to its 'pkg/msg/Type'; `message_counts` to its message count.
    """

    def __init__(self, bag_dir):
        self._dir = Path(bag_dir)
        info, metadata_path = _read_metadata(self._dir)
        self._files = [self._dir / Path(name).name
                       for name in _required(info, 'relative_file_paths', metadata_path)]
        self.topics = {}
        self.message_counts = {}
        self.channels = {}      # topic -> (schema bytes, channel metadata), to copy a topic
        for path in self._files:
            self._add_summary(_read_summary(path))
        listed = _required(info, 'message_count', metadata_path)
        stored = sum(self.message_counts.values())
        if listed != stored:
            raise MsgsError(f'{metadata_path} lists {listed} messages but the MCAP files of '
                            f'{self._dir} hold {stored}')

    def _add_summary(self, summary):
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            self.topics[channel.topic] = schema.name if schema else ''
            self.channels[channel.topic] = (schema.data if schema else b'', channel.metadata)
            self.message_counts[channel.topic] = self.message_counts.get(channel.topic, 0) + (
                summary.statistics.channel_message_counts.get(channel_id, 0))

    def _select(self, topics):
        if topics is None:
            return None
        selected = [topics] if isinstance(topics, str) else list(topics)
        for topic in selected:
            if topic not in self.topics:
                raise MsgsError(f"topic '{topic}' is not in bag {self._dir}")
        return selected

    def raw_messages(self, topics=None, log_time_order=True):
        """Iterator of (topic, log_time_ns, CDR bytes) in log-time order (ties: write order).

        topics: None for all, one topic name, or an iterable of names (MsgsError if unknown).
        log_time_order=False yields file order (cheaper; per topic that is write order).
        """
        selected = self._select(topics)
        streams = [self._file_messages(path, selected, log_time_order) for path in self._files]
        if len(streams) == 1:
            return streams[0]
        if not log_time_order:
            return itertools.chain(*streams)
        return heapq.merge(*streams, key=lambda item: item[1])

    def messages(self, topics=None):
        """Iterator of (topic, log_time_ns, deserialized rclpy message) in log-time order."""
        selected = self._select(topics)
        classes = {topic: message_class(self.topics[topic]) for topic in selected or self.topics}
        return self._deserialized(self.raw_messages(selected), classes)

    def _deserialized(self, raw_messages, classes):
        for topic, log_time_ns, data in raw_messages:
            try:
                msg = deserialize_message(data, classes[topic])
            except RuntimeError:  # rclpy's RMWError: the CDR does not match the type
                raise MsgsError(f"message of '{topic}' at {log_time_ns} ns in {self._dir} is not "
                                f"valid CDR of '{self.topics[topic]}'") from None
            yield topic, log_time_ns, msg

    def _file_messages(self, path, topics, log_time_order=True):
        try:
            with path.open('rb') as stream:
                reader = make_reader(stream, validate_crcs=True)
                for _, channel, message in reader.iter_messages(topics=topics,
                                                                log_time_order=log_time_order):
                    yield channel.topic, message.log_time, message.data
        except (*_DAMAGED, OSError) as err:
            raise MsgsError(f'{path} is corrupt: reading its messages failed with '
                            f'{type(err).__name__}') from None
