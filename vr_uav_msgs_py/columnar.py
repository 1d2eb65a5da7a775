"""Vectorized extraction of numeric fields from many CDR-serialized messages of one type.

`extract(raw, Odometry, {'x': 'pose.pose.position.x'})` reads every requested field of every
message straight from the serialized bytes with numpy, instead of one rclpy
`deserialize_message` per message (~100-200 us each).

A template message (the first of the most common length) is deserialized once; its byte layout
is computed and checked against rclpy by vr_uav_msgs_py.cdr_layout.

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
from rclpy.serialization import deserialize_message
from rosidl_parser.definition import AbstractNestedType, Array, BasicType, NamespacedType

from vr_uav_msgs_py.cdr_layout import (
    CDR_LE,
    NUMERIC,
    Layout,
    checked_layout,
    field_value,
    slot_types,
)

_MAX_LAYOUTS = 8  # layouts tried per batch; messages of further layouts go through rclpy
_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(\d+)\])?')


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
class _Group:
    """Messages that share one checked layout: their indices and (messages, length) bytes."""

    layout: Layout
    rows: np.ndarray
    block: np.ndarray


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
        slot = slot_types(cls).get(attr)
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
    if typename not in NUMERIC:
        raise ValueError(f"field '{name}': '{path}' is not a numeric field or sequence")
    wire, out = NUMERIC[typename]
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


def _layout(raw, index, msg_class, specs):
    """The checked layout of template `raw` with the fields' places, or None to use rclpy."""
    if bytes(raw[:2]) != CDR_LE:
        return None
    return checked_layout(raw, index, _deserialize(raw, msg_class, index), specs)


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
                field_value(spec, msg, row), spec.wire)) for spec in specs}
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
