"""Recover a rosbag2 MCAP bag whose writer was killed: `vr_uav_bag_recover BAG_DIR OUT_DIR`.

A bag that BagWriter closed ends with the MCAP summary, footer and metadata.yaml (written at
close). A recorder killed with SIGKILL leaves only `<folder>_0.mcap`: the magic, the header
record, then per completed chunk its chunk record and message indexes, and maybe one record
cut short by the kill. recover_bag reads the records in file order, stops at the first one
that is cut (or whose chunk fails its CRC), and copies the messages of every whole chunk
(topics, schemas, QoS, type hashes, log times and CDR bytes as recorded) into a new bag
written by BagWriter. Messages the writer still held in memory (its open chunk) were never
in the file and cannot be counted.
"""
import argparse
from dataclasses import dataclass, field
from io import BytesIO
import os
from pathlib import Path
import struct
import sys

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import MCAP0_MAGIC
import yaml

from vr_uav_msgs_py.bag import _DAMAGED, MESSAGE_ENCODING, PROFILE, BagWriter
from vr_uav_msgs_py.errors import MsgsError

RECORD_HEAD = struct.Struct('<BQ')  # opcode, content length (bytes)
# Chunk content before its records: start and end time (ns), uncompressed size (bytes),
# uncompressed CRC32; then the compression string and the records' length (bytes).
CHUNK_TIMES = struct.Struct('<QQQI')
LENGTH32 = struct.Struct('<I')
LENGTH64 = struct.Struct('<Q')
CHANNEL_ID = struct.Struct('<H')  # first field of a message record
RECORD_NAMES = {opcode: opcode.name.lower().replace('_', ' ') for opcode in Opcode}


@dataclass
class Recovery:
    """What recover_bag found and wrote.

    counts: messages recovered per topic (every topic of the whole records, in file order).
    lost: whole message records per topic in the cut record at the end of the file, which is
    not recovered; None if they cannot be counted (a compressed chunk). Empty if the file
    ends after a whole record.
    chunks: whole chunks recovered. kept_bytes: file offset (bytes) after the last record
    used; file_bytes: size of the .mcap (bytes). cut: name of the record the file ends
    inside ('chunk', 'message index', ...), or None. damaged: name of a whole record that
    fails its CRC or does not parse, where reading stopped, or None. closed: the data
    section was complete (the source bag had been closed).
    """

    counts: dict = field(default_factory=dict)
    lost: dict | None = field(default_factory=dict)
    chunks: int = 0
    kept_bytes: int = 0
    file_bytes: int = 0
    cut: str | None = None
    damaged: str | None = None
    closed: bool = False


class _Records:
    """Iterator of the whole records after the magic, in file order: (opcode, content bytes).

    start and end: offsets (bytes) of the last record returned and of the byte after it.
    cut: (opcode, partial content) of the record the file ends inside, else None.
    """

    def __init__(self, stream, size):
        self._stream = stream
        self._size = size
        self.start = self.end = len(MCAP0_MAGIC)
        self.cut = None

    def __iter__(self):
        return self

    def __next__(self):
        remaining = self._size - self.end
        if remaining <= 0 or self.cut is not None:
            raise StopIteration
        head = self._stream.read(min(RECORD_HEAD.size, remaining))
        if len(head) < RECORD_HEAD.size:
            self.cut = (head[0] if head else None, b'')
            raise StopIteration
        opcode, length = RECORD_HEAD.unpack(head)
        content = self._stream.read(min(length, remaining - RECORD_HEAD.size))
        if len(content) < length:
            self.cut = (opcode, content)
            raise StopIteration
        self.start, self.end = self.end, self.end + RECORD_HEAD.size + length
        return opcode, content


def _data(content):
    return ReadDataStream(BytesIO(content))


def _channel_id(content):
    return CHANNEL_ID.unpack_from(content)[0] if len(content) >= CHANNEL_ID.size else None


def _cut_chunk_messages(content):
    """Channel ids of the whole message records in the content of a cut, uncompressed chunk;
    None if compressed. Channel records found on the way are returned too."""
    messages, channels = [], []
    if len(content) < CHUNK_TIMES.size + LENGTH32.size:
        return messages, channels
    offset = CHUNK_TIMES.size
    (compression_length,) = LENGTH32.unpack_from(content, offset)
    offset += LENGTH32.size + compression_length + LENGTH64.size
    if compression_length:
        return None, channels
    while offset + RECORD_HEAD.size <= len(content):
        opcode, length = RECORD_HEAD.unpack_from(content, offset)
        body = content[offset + RECORD_HEAD.size:offset + RECORD_HEAD.size + length]
        if len(body) < length:
            break
        if opcode == Opcode.MESSAGE:
            messages.append(_channel_id(body))
        elif opcode == Opcode.CHANNEL:
            try:
                channels.append(Channel.read(_data(body)))
            except _DAMAGED:
                break
        offset += RECORD_HEAD.size + length
    return messages, channels


def _profiles(channel):
    """The offered QoS profiles (qos_to_dict mappings) in a channel's metadata."""
    try:
        profiles = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '')) or []
    except yaml.YAMLError:
        return []
    return [profile for profile in profiles if isinstance(profile, dict)] if isinstance(
        profiles, list) else []


class _Copy:
    """Schemas, channels and messages of the source, into a BagWriter opened on first use."""

    def __init__(self, path, out_dir):
        self._path = path
        self._out_dir = out_dir
        self.writer = None
        self.schemas = {}
        self.topics = {}  # channel id -> topic
        self.counts = {}

    def add(self, record):
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self._add_channel(record)
        elif isinstance(record, Message):
            topic = self.topics.get(record.channel_id)
            if topic is None:
                raise MsgsError(f'{self._path} has a message on channel {record.channel_id}, '
                                'which no record before it defines')
            self.writer.write(topic, record.data, record.log_time)
            self.counts[topic] += 1

    def _add_channel(self, channel):
        schema = self.schemas.get(channel.schema_id)
        if schema is None:
            raise MsgsError(f"{self._path} has topic '{channel.topic}' without a schema "
                            'before it, so its type is unknown')
        if channel.message_encoding != MESSAGE_ENCODING:
            raise MsgsError(f"{self._path} stores topic '{channel.topic}' as "
                            f"'{channel.message_encoding}', not '{MESSAGE_ENCODING}'")
        if self.writer is None:
            self.writer = BagWriter(self._out_dir)
        self.writer.add_topic(channel.topic, schema.name, _profiles(channel),
                              definition=schema.data,
                              hash_string=channel.metadata.get('topic_type_hash', ''))
        self.topics[channel.id] = channel.topic
        self.counts.setdefault(channel.topic, 0)


def _source_file(bag_dir):
    if not bag_dir.is_dir():
        raise MsgsError(f'bag folder {bag_dir} does not exist')
    files = sorted(bag_dir.glob('*.mcap'))
    if len(files) != 1:
        raise MsgsError(f'bag folder {bag_dir} holds {len(files)} .mcap files; recovery '
                        'handles a bag of exactly one')
    return files[0]


def _check_header(path, records):
    """The first whole record must be the MCAP header of a 'ros2' profile file."""
    first = next(records, None)
    if first is None:
        raise MsgsError(f'{path} ends before its first record is whole; there is nothing to '
                        'recover')
    opcode, content = first
    if opcode != Opcode.HEADER:
        raise MsgsError(f'{path} does not start with an MCAP header record')
    try:
        profile = Header.read(_data(content)).profile
    except _DAMAGED:
        raise MsgsError(f'{path} has a damaged MCAP header record') from None
    if profile != PROFILE:
        raise MsgsError(f"{path} has MCAP profile '{profile}', not '{PROFILE}'")


def recover_bag(bag_dir, out_dir):
    """Write the messages of every whole chunk of bag_dir's .mcap into a new bag at out_dir.

    bag_dir may lack metadata.yaml and the MCAP summary and footer (a killed recorder);
    a closed bag is copied whole. Reading stops at the first record the file ends inside,
    or at a chunk that fails its CRC. Returns a Recovery (counts per topic). MsgsError if
    out_dir exists (nothing is overwritten), or if no whole chunk defines a topic.
    """
    bag_dir, out_dir = Path(bag_dir), Path(out_dir)
    if out_dir.exists():
        raise MsgsError(f'{out_dir} already exists; recovery writes a new bag folder and '
                        'refuses to overwrite anything')
    path = _source_file(bag_dir)
    result = Recovery()
    copy = _Copy(path, out_dir)
    try:
        with path.open('rb') as stream:
            result.file_bytes = os.fstat(stream.fileno()).st_size
            if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
                raise MsgsError(f'{path} is not an MCAP file (it lacks the MCAP magic bytes)')
            records = _Records(stream, result.file_bytes)
            _check_header(path, records)
            _copy_records(records, copy, result)
    except OSError as err:
        raise MsgsError(f'recovering {path} into {out_dir} failed ({err.strerror})') from None
    finally:
        if copy.writer is not None:
            copy.writer.close()
    if copy.writer is None:
        raise MsgsError(f'{path} holds no whole chunk ({result.file_bytes} bytes); there is '
                        'nothing to recover')
    result.counts = copy.counts
    return result


def _copy_records(records, copy, result):
    """Copy whole records until the data section ends, the file is cut or a chunk is bad."""
    for opcode, content in records:
        if opcode == Opcode.DATA_END:
            result.closed = True
            result.kept_bytes = records.end
            return
        try:
            if opcode == Opcode.CHUNK:
                chunk_records = breakup_chunk(Chunk.read(_data(content)), validate_crc=True)
            elif opcode == Opcode.SCHEMA:
                chunk_records = [Schema.read(_data(content))]
            elif opcode == Opcode.CHANNEL:
                chunk_records = [Channel.read(_data(content))]
            elif opcode == Opcode.MESSAGE:
                chunk_records = [Message.read(_data(content), len(content))]
            else:  # indexes, metadata, attachments: rebuilt or not copied
                continue
        except _DAMAGED:  # a whole record that does not parse or fails its CRC
            result.damaged = RECORD_NAMES.get(opcode, f'unknown (opcode {opcode})')
            result.kept_bytes = records.start
            result.lost = None
            return
        for record in chunk_records:
            copy.add(record)
        if opcode == Opcode.CHUNK:
            result.chunks += 1
    result.kept_bytes = records.end
    if records.cut is not None:
        _count_cut(records.cut, copy, result)


def _count_cut(cut, copy, result):
    """Name the cut record and count the whole messages inside it, per topic."""
    opcode, content = cut
    result.cut = RECORD_NAMES.get(opcode, f'unknown (opcode {opcode})')
    channels = []
    if opcode == Opcode.CHUNK:
        ids, channels = _cut_chunk_messages(content)
    elif opcode == Opcode.MESSAGE:
        ids = [_channel_id(content)]
    else:
        ids = []
    if ids is None:
        result.lost = None
        return
    topics = dict(copy.topics) | {channel.id: channel.topic for channel in channels}
    result.lost = {}
    for channel_id in ids:
        topic = topics.get(channel_id, f'(channel {channel_id})')
        result.lost[topic] = result.lost.get(topic, 0) + 1


def _report(result, bag_dir, out_dir):
    """One line per topic, then one line on where the file ended."""
    lost = result.lost
    lines = []
    for topic in dict.fromkeys([*result.counts, *(lost or {})]):
        tail = '?' if lost is None else lost.get(topic, 0)
        lines.append(f'{topic}: {result.counts.get(topic, 0)} recovered, {tail} lost in the '
                     'truncated tail')
    total = sum(result.counts.values())
    dropped = result.file_bytes - result.kept_bytes
    if result.closed:
        ending = 'the bag had been closed, so nothing was lost'
    elif result.damaged:
        ending = (f'reading stopped at a damaged {result.damaged} record at byte '
                  f'{result.kept_bytes}, dropping the last {dropped} bytes')
    elif result.cut:
        ending = (f'the file ends inside a {result.cut} record at byte {result.kept_bytes}, '
                  f'whose {dropped} bytes were dropped')
    else:
        ending = 'the file ends after a whole record'
    lines.append(f'{total} messages of {result.chunks} whole chunks of {bag_dir} written to '
                 f'{out_dir}; {ending}')
    return lines


def main(argv=None):
    """Console entry: recover BAG_DIR into OUT_DIR; exit 2 with one sentence on MsgsError."""
    parser = argparse.ArgumentParser(prog='vr_uav_bag_recover',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('bag_dir', metavar='BAG_DIR', type=Path,
                        help='bag folder left by a killed recorder')
    parser.add_argument('out_dir', metavar='OUT_DIR', type=Path,
                        help='new bag folder to write (must not exist)')
    args = parser.parse_args(argv)
    try:
        result = recover_bag(args.bag_dir, args.out_dir)
    except MsgsError as error:
        print(f'vr_uav_bag_recover: {error}', file=sys.stderr)
        return 2
    for line in _report(result, args.bag_dir, args.out_dir):
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
