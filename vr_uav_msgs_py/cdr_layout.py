"""The byte layout of one CDR-serialized message, computed and checked against rclpy.

Plain CDR (encapsulation 0x0001, little-endian, what rmw_fastrtps writes) puts every field at
an offset fixed by the message type and its string and sequence lengths alone. A template
message (columnar: the first of the most common length) is deserialized once and its layout
computed with the CDR alignment rules: where each numeric field, each length prefix and each
padding byte is. Padding holds arbitrary bytes (Fast-CDR does not clear it), so it is never
compared. The computed layout is checked against rclpy before it is trusted: total length, the
counts in the length prefixes, and re-serializations of the template with all values and string
characters changed, and with each requested field changed in every byte, which must change
exactly the bytes the layout predicts (padding aside).

Fields are addressed by parsed paths, tuples of (attribute, index or None) steps.
"""
from dataclasses import dataclass

import numpy as np
from rclpy.serialization import serialize_message
from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractString,
    Array,
    BasicType,
    NamespacedType,
)

# Numeric ROS types: (CDR little-endian dtype, output dtype).
NUMERIC = {
    'double': ('<f8', np.float64), 'float': ('<f4', np.float64),
    'int8': ('i1', np.int64), 'uint8': ('u1', np.int64),
    'int16': ('<i2', np.int64), 'uint16': ('<u2', np.int64),
    'int32': ('<i4', np.int64), 'uint32': ('<u4', np.int64),
    'int64': ('<i8', np.int64), 'uint64': ('<u8', np.uint64),
}
# Leaves whose bytes are values (bools too, though they are not extracted).
_VALUE_DTYPES = {name: np.dtype(wire) for name, (wire, _) in NUMERIC.items()}
_VALUE_DTYPES['boolean'] = np.dtype('?')
_SIZES = {name: dtype.itemsize for name, dtype in _VALUE_DTYPES.items()} | {'octet': 1, 'char': 1}
CDR_LE = b'\x00\x01'
_HEADER = 4  # encapsulation: 2 bytes kind, 2 bytes options
_MAX_TRAILING = 7  # rmw may pad the end of a fixed-size message
_SEED = 20240521


@dataclass(frozen=True)
class Layout:
    """A checked template: its bytes, the bytes every message must share, each field's place."""

    index: int
    template: np.ndarray
    fixed: np.ndarray
    places: dict[str, tuple[int, int]]  # output name -> (offset, element count)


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
        slots = slot_types(type(msg))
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


def slot_types(cls):
    """Field name -> rosidl type of a message class."""
    return dict(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True))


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


def field_value(spec, msg, index):
    """The field's value in deserialized message number `index`."""
    try:
        return _get(msg, spec.steps, index)
    except ValueError as exc:
        raise ValueError(f'{spec.where()}: {exc}') from None


def checked_layout(raw, index, msg, specs):
    """The checked layout of template `raw` (rclpy's `msg`, little-endian CDR) with the fields'
    places, or None to use rclpy."""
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
    return Layout(index, template, fixed, places)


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
    for attr, slot in slot_types(type(msg)).items():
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
    original = field_value(spec, msg, probe.index)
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
