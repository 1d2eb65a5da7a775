"""Vectorized extraction of numeric fields from many CDR-serialized messages of one type.

`extract(raw, Odometry, {'x': 'pose.pose.position.x'})` reads every requested field of every
message straight from the serialized bytes with numpy, instead of one rclpy
`deserialize_message` per message (~100-200 us each).

Plain CDR (encapsulation 0x0001, little-endian, what rmw_fastrtps writes) puts every field at
an offset fixed by the message type and its string and sequence lengths alone. A template
message (the first of the most common length) is deserialized once and its layout computed
with the CDR alignment rules: where each numeric field, each length prefix and each padding
byte is. Padding holds arbitrary bytes (Fast-CDR does not clear it), so it is never compared.
The computed layout is checked against rclpy before it is trusted: total length, the counts in
the length prefixes, and re-serializations of the template with all values and string
characters changed, and with each requested field changed in every byte, which must change
exactly the bytes the layout predicts (padding aside).

A message with the template's length, encapsulation header and length prefixes has the
template's layout (string contents and values do not move anything), so its fields are read
at the template's offsets with strided numpy views. Messages that do not match get a template
of their own, for up to _MAX_LAYOUTS layouts per batch; the rest (or everything from a template
that is not little-endian CDR or fails a check) is deserialized with rclpy. The numbers are
always rclpy's.

Paths are dotted attribute names with optional `[index]` (`'points[0].transforms[0].rotation.w'`,
`'effort[3]'`). A path ending in a whole sequence or array gives an (n, k) array, k equal in
every message; any other path gives (n,). Dtypes: float64 for float64 and float32 fields,
int64 for integer fields, uint64 for uint64 fields (which int64 cannot hold).
"""
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import importlib
import re

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractString,
    Array,
    BasicType,
    NamespacedType,
)

# Numeric ROS types: (CDR little-endian dtype, output dtype).
_NUMERIC = {
    'double': ('<f8', np.float64), 'float': ('<f4', np.float64),
    'int8': ('i1', np.int64), 'uint8': ('u1', np.int64),
    'int16': ('<i2', np.int64), 'uint16': ('<u2', np.int64),
    'int32': ('<i4', np.int64), 'uint32': ('<u4', np.int64),
    'int64': ('<i8', np.int64), 'uint64': ('<u8', np.uint64),
}
# Leaves whose bytes are values (bools too, though they are not extracted).
_VALUE_DTYPES = {name: np.dtype(wire) for name, (wire, _) in _NUMERIC.items()}
_VALUE_DTYPES['boolean'] = np.dtype('?')
_SIZES = {name: dtype.itemsize for name, dtype in _VALUE_DTYPES.items()} | {'octet': 1, 'char': 1}
_CDR_LE = b'\x00\x01'
_HEADER = 4  # encapsulation: 2 bytes kind, 2 bytes options
_MAX_TRAILING = 7  # rmw may pad the end of a fixed-size message
_MAX_LAYOUTS = 8  # layouts tried per batch; messages of further layouts go through rclpy
_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(\d+)\])?')
_SEED = 20240521


@dataclass(frozen=True)
class _Field:
    """One requested field: output name, parsed path and the type of what it ends in."""

    name: str
    path: str
    steps: tuple[tuple[str, int | None], ...]
    wire: np.dtype
    out: type
    is_array: bool
    size: int | None  # element count known from the type (fixed-size array), else None

    def where(self):
        """The field as error messages name it."""
        return f"field '{self.name}' ('{self.path}')"


@dataclass(frozen=True)
class _Layout:
    """A checked template: its bytes, the bytes every message must share, each field's place."""

    index: int
    template: np.ndarray
    fixed: np.ndarray
    places: dict[str, tuple[int, int]]  # output name -> (offset, element count)


@dataclass(frozen=True)
class _Group:
    """Messages that share one checked layout: their indices and (messages, length) bytes."""

    layout: _Layout
    rows: np.ndarray
    block: np.ndarray


@dataclass(frozen=True)
class _Probe:
    """The template message, and what its re-serializations are compared with."""

    raw: bytes
    index: int
    base: np.ndarray  # rclpy's re-serialization of the template
    meaningful: np.ndarray  # True where a byte is not padding

    def changes_only(self, buffer, ranges):
        """Whether `buffer` is the template changed in exactly `ranges` (padding aside)."""
        if buffer.size != self.base.size:
            return False
        changed = (buffer != self.base) & self.meaningful
        return np.array_equal(changed, _mask(self.base.size, ranges))


class _UnsupportedTypeError(Exception):
    """A type whose CDR layout this module does not compute (wstring, long double, ...)."""


class _CdrLayout:
    """Byte layout of one message in plain CDR: values, length prefixes, padding."""

    def __init__(self, msg):
        """Walk `msg` as Fast-CDR serializes it (alignment relative to the payload)."""
        self.size = _HEADER
        self.padding = []  # (start, stop): alignment bytes, arbitrary content
        self.prefixes = []  # (position, count): uint32 lengths of strings and sequences
        self.changing = []  # (start, stop): numeric, bool and string-character bytes
        self.leaves = {}  # path steps -> (offset, count) of numeric and bool leaves
        self._message(msg, ())

    def _align(self, size):
        pad = -(self.size - _HEADER) % size
        self.padding.append((self.size, self.size + pad))
        self.size += pad

    def _prefix(self, count):
        self._align(4)
        self.prefixes.append((self.size, count))
        self.size += 4

    def _message(self, msg, path):
        slots = _slot_types(type(msg))
        if not slots:
            self.size += 1  # rosidl's structure_needs_at_least_one_member (uint8)
        for attr, slot in slots.items():
            self._member(getattr(msg, attr), slot, (*path, (attr, None)))

    def _member(self, value, slot, path):
        if isinstance(slot, NamespacedType):
            self._message(value, path)
        elif isinstance(slot, AbstractString):
            self._string(value)
        elif isinstance(slot, BasicType):
            self._values(path, slot.typename, 1)
        elif isinstance(slot, AbstractNestedType):
            self._nested(value, slot, path)
        else:
            raise _UnsupportedTypeError(type(slot).__name__)

    def _nested(self, value, slot, path):
        if not isinstance(slot, Array):
            self._prefix(len(value))
        element = slot.value_type
        if isinstance(element, BasicType):
            self._values(path, element.typename, len(value))
            return
        *head, (attr, _) = path
        for position, item in enumerate(value):
            self._member(item, element, (*head, (attr, position)))

    def _values(self, path, typename, count):
        if typename not in _SIZES:
            raise _UnsupportedTypeError(typename)
        size = _SIZES[typename]
        self._align(size)
        if typename in _VALUE_DTYPES:
            self.leaves[path] = (self.size, count)
            self.changing.append((self.size, self.size + size * count))
        self.size += size * count

    def _string(self, value):
        data = value.encode()
        self._prefix(len(data) + 1)
        self.changing.append((self.size, self.size + len(data)))
        self.size += len(data) + 1


def extract(raw_messages: Sequence[bytes], msg_class,
            fields: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Numeric fields of CDR-serialized `msg_class` messages, one array per output name.

    `fields` maps output names to attribute paths. Raises ValueError for a path that does not
    name a numeric field of `msg_class`, an index out of range in a message, a sequence whose
    length differs between messages, a message rclpy cannot deserialize, or an empty batch
    asking for a sequence (whose length is then unknown).
    """
    specs = [_parse(name, path, msg_class) for name, path in fields.items()]
    if not specs:
        return {}
    if not raw_messages:
        return {spec.name: _empty(spec) for spec in specs}
    groups, slow_rows = _groups(raw_messages, msg_class, specs)
    slow = _slow_values(raw_messages, msg_class, specs, slow_rows)
    return {spec.name: _column(spec, len(raw_messages), groups, slow) for spec in specs}


def extract_valid(raw_messages: Sequence[bytes], msg_class, fields: Mapping[str, str]):
    """extract() of the messages that fit, and why the others do not.

    Returns (columns, kept, skipped): `columns` as extract() gives them, for the kept messages
    only; `kept` their indices in raw_messages (int64, ascending); `skipped` {index: reason}
    of the others: a message rclpy cannot deserialize, one lacking an indexed element, or one
    whose sequence has another length than most messages' (counted per message, a layout's
    messages by its template). For a batch mixing one writer's messages with foreign or
    malformed ones. ValueError only for a path that does not name a numeric field.
    """
    specs = [_parse(name, path, msg_class) for name, path in fields.items()]
    everything = np.arange(len(raw_messages), dtype=np.int64)
    if not specs or not raw_messages:
        return extract(raw_messages, msg_class, fields), everything, {}
    skipped = {}
    groups, slow_rows = _groups(raw_messages, msg_class, specs, skipped)
    slow = _slow_values(raw_messages, msg_class, specs, slow_rows, skipped)
    groups = _fitting(specs, groups, slow, skipped)
    kept = np.setdiff1d(everything, np.fromiter(skipped, np.int64, len(skipped)))
    if kept.size == 0:
        return ({spec.name: np.empty((0, spec.size or 0) if spec.is_array else 0, spec.out)
                 for spec in specs}, kept, skipped)
    return ({spec.name: _column(spec, len(raw_messages), groups, slow)[kept]
             for spec in specs}, kept, skipped)


def _parse(name, path, msg_class):
    """Check `path` against the type of `msg_class` and describe the field it ends in."""
    if not hasattr(msg_class, 'SLOT_TYPES'):
        raise ValueError(f'{msg_class!r} is not a ROS message class')
    cls, slot, steps = msg_class, None, []
    for part in path.split('.'):
        if slot is not None:
            cls = _nested_class(name, path, slot, steps[-1][0])
        match = _STEP.fullmatch(part)
        if match is None:
            raise ValueError(f"field '{name}': '{part}' in path '{path}' is not NAME or "
                             'NAME[INDEX]')
        attr, index = match.group(1), match.group(2)
        slot = _slot_types(cls).get(attr)
        if slot is None:
            raise ValueError(f"field '{name}': {cls.__name__} has no field '{attr}' "
                             f"(path '{path}')")
        if index is not None:
            if not isinstance(slot, AbstractNestedType):
                raise ValueError(f"field '{name}': '{attr}' in path '{path}' is not a "
                                 'sequence and cannot be indexed')
            slot = slot.value_type
        steps.append((attr, None if index is None else int(index)))
    return _leaf_field(name, path, tuple(steps), slot)


def _slot_types(cls):
    """Field name -> rosidl type of a message class."""
    return dict(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True))


def _nested_class(name, path, slot, attr):
    """The message class of `slot`, which the path continues into."""
    if not isinstance(slot, NamespacedType):
        kind = 'a sequence (index it)' if isinstance(slot, AbstractNestedType) else 'not a message'
        raise ValueError(f"field '{name}': '{attr}' in path '{path}' is {kind}")
    return getattr(importlib.import_module('.'.join(slot.namespaces)), slot.name)


def _leaf_field(name, path, steps, slot):
    """The _Field of a path ending in `slot`, which must be numeric or an array of numbers."""
    is_array = isinstance(slot, AbstractNestedType)
    element = slot.value_type if is_array else slot
    typename = element.typename if isinstance(element, BasicType) else None
    if typename not in _NUMERIC:
        raise ValueError(f"field '{name}': '{path}' is not a numeric field or sequence")
    wire, out = _NUMERIC[typename]
    size = slot.size if isinstance(slot, Array) else None
    return _Field(name, path, steps, np.dtype(wire), out, is_array, size)


def _empty(spec):
    """The zero-message array of a field, if its shape follows from the type."""
    if not spec.is_array:
        return np.empty(0, spec.out)
    if spec.size is None:
        raise ValueError(f'{spec.where()} is a sequence; its length cannot be known without '
                         'messages')
    return np.empty((0, spec.size), spec.out)


def _groups(raw_messages, msg_class, specs, skipped=None):
    """Messages grouped by checked layout (at most _MAX_LAYOUTS), and the indices of the rest.

    Each group's template is the first remaining message of the most common remaining length.
    With `skipped` (a dict), a template that does not deserialize or lacks an indexed element
    goes there with the reason (at most _MAX_LAYOUTS of them) instead of raising.
    """
    lengths = np.fromiter(map(len, raw_messages), np.int64, len(raw_messages))
    remaining, groups, failures = np.arange(lengths.size), [], 0
    while remaining.size and len(groups) < _MAX_LAYOUTS and failures < _MAX_LAYOUTS:
        index = int(remaining[_template_position(lengths[remaining])])
        try:
            layout = _layout(raw_messages[index], index, msg_class, specs)
        except ValueError as exc:
            if skipped is None:
                raise
            skipped[index] = str(exc)
            remaining, failures = remaining[remaining != index], failures + 1
            continue
        if layout is None:
            break
        groups.append(_group(raw_messages, lengths, remaining, layout))
        remaining = np.setdiff1d(remaining, groups[-1].rows, assume_unique=True)
    return groups, remaining


def _template_position(lengths):
    """Position of the first of the most common lengths."""
    if (lengths == lengths[0]).all():
        return 0
    _, inverse, counts = np.unique(lengths, return_inverse=True, return_counts=True)
    return int(np.argmax(counts[inverse]))


def _deserialize(raw, msg_class, index):
    """rclpy's message from `raw`, errors naming the message."""
    try:
        return deserialize_message(raw, msg_class)
    except Exception as exc:  # rclpy raises several types for malformed data
        raise ValueError(f'message {index} cannot be deserialized as {msg_class.__name__}: '
                         f'{exc}') from exc


def _get(msg, steps, index=None):
    """The value at `steps` in `msg`; `index` names the message in errors."""
    value = msg
    for attr, position in steps:
        value = getattr(value, attr)
        if position is not None:
            if position >= len(value):
                raise ValueError(f"'{attr}' has {len(value)} elements, index {position} is out "
                                 f'of range in message {index}')
            value = value[position]
    return value


def _set(msg, steps, value):
    """Set the value at `steps` in `msg`."""
    parent = _get(msg, steps[:-1])
    attr, position = steps[-1]
    if position is None:
        setattr(parent, attr, value)
    else:
        getattr(parent, attr)[position] = value


def _field_value(spec, msg, index):
    """The field's value in deserialized message number `index`."""
    try:
        return _get(msg, spec.steps, index)
    except ValueError as exc:
        raise ValueError(f'{spec.where()}: {exc}') from None


def _layout(raw, index, msg_class, specs):
    """The checked layout of template `raw` with the fields' places, or None to use rclpy."""
    if bytes(raw[:2]) != _CDR_LE:
        return None
    msg = _deserialize(raw, msg_class, index)
    try:
        cdr = _CdrLayout(msg)
    except _UnsupportedTypeError:
        return None
    template = np.frombuffer(raw, np.uint8)
    base = _serialized(msg)
    if not _lengths_match(cdr, template, base):
        return None
    meaningful = ~_mask(template.size, [*cdr.padding, (cdr.size, template.size)])
    probe = _Probe(raw, index, base, meaningful)
    rng = np.random.default_rng(_SEED)
    places = {}
    for spec in specs:
        places[spec.name] = _checked_place(spec, msg, probe, cdr, rng)
        if places[spec.name] is None:
            return None
    if not probe.changes_only(_serialized(_all_changed(msg, rng)), cdr.changing):
        return None
    fixed = np.flatnonzero(_mask(template.size, [(0, _HEADER)] + [
        (position, position + 4) for position, _ in cdr.prefixes]))
    return _Layout(index, template, fixed, places)


def _serialized(msg):
    """The CDR bytes of `msg` as a uint8 array."""
    return np.frombuffer(serialize_message(msg), np.uint8)


def _mask(size, ranges):
    """Boolean mask of `size` bytes, True in the (start, stop) ranges."""
    mask = np.zeros(size, bool)
    for start, stop in ranges:
        mask[start:stop] = True
    return mask


def _lengths_match(cdr, template, base):
    """Whether the computed layout has the template's size and length-prefix counts."""
    if base.size != template.size or not 0 <= template.size - cdr.size <= _MAX_TRAILING:
        return False
    return all(int.from_bytes(template[position:position + 4].tobytes(), 'little') == count
               for position, count in cdr.prefixes)


def _all_changed(msg, rng):
    """`msg` with every numeric and bool value and every string character changed (in place)."""
    for attr, slot in _slot_types(type(msg)).items():
        setattr(msg, attr, _changed(getattr(msg, attr), slot, rng))
    return msg


def _changed(value, slot, rng):
    """`value` of rosidl type `slot` with every value byte and string character changed."""
    if isinstance(slot, NamespacedType):
        return _all_changed(value, rng)
    if isinstance(slot, AbstractString):
        return ''.join('b' if byte == ord('a') else 'a' for byte in value.encode())
    nested = isinstance(slot, AbstractNestedType)
    element = slot.value_type if nested else slot
    if not isinstance(element, BasicType):
        return [_changed(item, element, rng) for item in value]
    if element.typename not in _VALUE_DTYPES:
        return value
    dtype = _VALUE_DTYPES[element.typename]
    other = _other_values(np.atleast_1d(np.asarray(value, dtype)), rng)
    return other.tolist() if nested else other.item()


def _other_values(values, rng):
    """Finite values of `values`' dtype that differ from `values` in every byte."""
    if values.dtype == np.bool_:
        return ~values
    other = values.copy()
    todo = np.ones(values.shape, bool)
    while todo.any():
        other[todo] = np.frombuffer(rng.bytes(int(todo.sum()) * values.itemsize), values.dtype)
        same_byte = (_bytes(other) == _bytes(values)).any(axis=-1)
        todo = same_byte | ~np.isfinite(other)
    return other


def _bytes(values):
    """The bytes of each element of 1-D `values`, one row per element."""
    return values.view(np.uint8).reshape(values.size, values.itemsize)


def _checked_place(spec, msg, probe, cdr, rng):
    """(offset, element count) of a field in the template, or None if rclpy disagrees.

    The template's bytes there must hold the field's values, and the template `msg` with the
    field changed in every byte must serialize with exactly those bytes changed. `msg` is
    restored afterwards.
    """
    original = _field_value(spec, msg, probe.index)
    values = np.atleast_1d(np.asarray(original, spec.wire))
    *head, (attr, position) = spec.steps
    offset, count = cdr.leaves[(*head, (attr, None))]
    if position is not None:
        offset, count = offset + position * spec.wire.itemsize, 1
    stop = offset + values.nbytes
    other = _other_values(values, rng)
    _set(msg, spec.steps, other.tolist() if spec.is_array else other.item())
    buffer = _serialized(msg)
    _set(msg, spec.steps, original)
    ok = (count == values.size and bytes(probe.raw[offset:stop]) == values.tobytes()
          and probe.changes_only(buffer, [(offset, stop)])
          and buffer[offset:stop].tobytes() == other.tobytes())
    return (offset, count) if ok else None


def _group(raw_messages, lengths, candidates, layout):
    """The messages among `candidates` with the layout of its template (which is one)."""
    rows = candidates[lengths[candidates] == layout.template.size]
    if rows.size == lengths.size:
        blob = b''.join(raw_messages)
    else:
        blob = b''.join([raw_messages[i] for i in rows])
    block = np.frombuffer(blob, np.uint8).reshape(rows.size, layout.template.size)
    same = (block[:, layout.fixed] == layout.template[layout.fixed]).all(axis=1)
    if same.all():
        return _Group(layout, rows, block)
    return _Group(layout, rows[same], block[same])


def _slow_values(raw_messages, msg_class, specs, rows, skipped=None):
    """{index: {field name: values (k,)}} of messages read through rclpy. With `skipped` (a
    dict), one that does not deserialize or lacks an indexed element goes there instead."""
    values = {}
    for row in map(int, rows):
        try:
            msg = _deserialize(raw_messages[row], msg_class, row)
            values[row] = {spec.name: np.atleast_1d(np.asarray(
                _field_value(spec, msg, row), spec.wire)) for spec in specs}
        except ValueError as exc:
            if skipped is None:
                raise
            skipped[row] = str(exc)
    return values


def _fitting(specs, groups, slow, skipped):
    """The groups (and, in place, the slow messages) whose element counts are those of most
    messages, field by field; the others go to `skipped` with the reason."""
    for spec in specs:
        counts = {}
        for group in groups:
            count = group.layout.places[spec.name][1]
            counts[count] = counts.get(count, 0) + group.rows.size
        for values in slow.values():
            counts[values[spec.name].size] = counts.get(values[spec.name].size, 0) + 1
        if len(counts) < 2:
            continue
        usual = max(counts, key=counts.get)
        reason = f'{spec.where()} has {{}} elements where most messages have {usual}'
        fitting = []
        for group in groups:
            count = group.layout.places[spec.name][1]
            if count == usual:
                fitting.append(group)
            else:
                skipped.update(dict.fromkeys(group.rows.tolist(), reason.format(count)))
        groups = fitting
        for row in [row for row, values in slow.items() if values[spec.name].size != usual]:
            skipped[row] = reason.format(slow.pop(row)[spec.name].size)
    return groups


def _column(spec, size, groups, slow):
    """The output array of one field: groups read from their bytes, the rest (slow: as
    _slow_values gives them) from rclpy."""
    known = [(group.layout.places[spec.name][1], group.layout.index) for group in groups]
    count = _count(spec, known + [(values[spec.name].size, row)
                                  for row, values in slow.items()])
    out = np.empty((size, count), spec.out)
    for group in groups:
        offset = group.layout.places[spec.name][0]
        stop = offset + count * spec.wire.itemsize
        out[group.rows] = group.block[:, offset:stop].view(spec.wire)
    if slow:
        rows = np.fromiter(slow, np.int64, len(slow))
        out[rows] = np.asarray([values[spec.name] for values in slow.values()],
                               spec.wire).reshape(len(slow), count)
    return out if spec.is_array else out[:, 0]


def _count(spec, known):
    """Element count of the field from (count, message index) pairs, which must agree."""
    count, where = known[0]
    for other, other_where in known[1:]:
        if other != count:
            raise ValueError(f'{spec.where()} has {count} elements in message {where} and '
                             f'{other} in message {other_where}')
    return count
