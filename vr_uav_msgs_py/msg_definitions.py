"""Message types by name, as rosbag2 (Jazzy) describes them: the installed .msg text with its
dependencies (the 'ros2msg' schema of a bag), the RIHS01 type hash, and the rclpy class.
Looked up in the ament index (AMENT_PREFIX_PATH, then this install's own prefix:
install.share_directory); MsgsError names a type that is not there.
"""
import functools
import importlib
import json
from pathlib import Path
import re

from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.install import share_directory

# The three patterns below are rosbag2_cpp's (jazzy, local_message_definition_source.cpp).
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_DELIMITER = '=' * 80 + '\n'


def _msg_file(msg_type):
    """Path of the installed .msg of 'pkg/msg/Type' (or 'pkg/Type') in the ament index."""
    match = _TYPE_NAME.match(msg_type)
    if match is None:
        raise MsgsError(f"message type '{msg_type}' is not of the form pkg/msg/Type")
    package, name = match.groups()
    try:
        share = share_directory(package)
    except MsgsError as error:
        raise MsgsError(f"message type '{msg_type}': {error}") from None
    return Path(share, 'msg', f'{name}.msg')


@functools.cache
def _msg_text(msg_type):
    path = _msg_file(msg_type)
    try:
        return path.read_text(encoding='utf-8')
    except OSError:
        raise MsgsError(f"{path} (the definition of '{msg_type}') cannot be read") from None


def _dependencies(text, package):
    """Sorted non-primitive field types of a .msg text, 'pkg/Type' (own package if bare)."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type not in _PRIMITIVES:
            found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.cache
def message_definition(msg_type):
    """Full 'ros2msg' schema text of msg_type, byte for byte as rosbag2 (jazzy) builds it.

    The root .msg text, then depth-first for each dependency not yet seen (sorted per level):
    '\\n', a line of 80 '=', 'MSG: pkg/Type', and that type's .msg text, raw.
    """
    seen = set()

    def expand(name):
        text = _msg_text(name)
        parts = [text]
        for dependency in _dependencies(text, name.split('/')[0]):
            if dependency not in seen:
                seen.add(dependency)
                parts += ['\n', _DELIMITER, f'MSG: {dependency}\n', expand(dependency)]
        return ''.join(parts)

    return expand(msg_type)


@functools.cache
def type_hash(msg_type):
    """RIHS01 type hash of 'pkg/msg/Type' from the .json rosidl installs; '' if unavailable."""
    path = _msg_file(msg_type).with_suffix('.json')
    try:
        hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
    except (OSError, ValueError, KeyError):
        return ''
    return next((item['hash_string'] for item in hashes if item['type_name'] == msg_type), '')


def message_class(msg_type):
    """The rclpy message class of 'pkg/msg/Type'; MsgsError if it cannot be imported."""
    package, _, name = msg_type.rpartition('/')
    try:
        return getattr(importlib.import_module(package.replace('/', '.')), name)
    except (ImportError, AttributeError, ValueError):
        raise MsgsError(f"message type '{msg_type}' cannot be imported") from None
