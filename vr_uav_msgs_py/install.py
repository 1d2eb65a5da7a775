"""Where the installed packages are: the ament index of AMENT_PREFIX_PATH, then this install's
own prefix, so every tool and node finds its share directory (config, message definitions,
executables) without AMENT_PREFIX_PATH set (README's first command runs
`.venv/bin/vr_uav_offline` straight from a fresh shell).

A package is installed in a prefix P when P/share/ament_index/resource_index/packages/<name>
exists (ament_index_python's rule); its share directory is P/share/<name>. This install's own
prefix is the one holding vr_uav_msgs_py's site-packages (<prefix>/lib/pythonX.Y/
site-packages/vr_uav_msgs_py: a pip install into a venv, a colcon install), else sys.prefix
(the interpreter's, where the ROS wheels install their share dirs). Pure: no rclpy import;
ament_index_python is not needed either (it raises OSError when AMENT_PREFIX_PATH is unset).
"""
import os
from pathlib import Path
import sys

from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.roster import PACKAGE

_MARKERS = Path('share') / 'ament_index' / 'resource_index' / 'packages'


def own_prefixes():
    """The prefixes of this install: the one above vr_uav_msgs_py's site-packages, and
    sys.prefix (in that order, without repeats)."""
    parents = Path(__file__).resolve().parents
    above = [parents[4]] if len(parents) > 4 and parents[1].name.endswith('-packages') else []
    return list(dict.fromkeys([*above, Path(sys.prefix)]))


def search_prefixes():
    """AMENT_PREFIX_PATH's prefixes in order (if set), then own_prefixes()."""
    listed = [Path(entry) for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
              if entry]
    return list(dict.fromkeys(listed + own_prefixes()))


def package_prefix(package):
    """The first prefix of search_prefixes() that installs `package`; MsgsError (one
    sentence naming the prefixes looked in) if none does."""
    for prefix in search_prefixes():
        if (prefix / _MARKERS / package).exists():
            return prefix
    where = ', '.join(str(prefix) for prefix in search_prefixes())
    raise MsgsError(f"package '{package}' is not installed in any prefix looked in ({where}: "
                    'AMENT_PREFIX_PATH, then this install); reinstall it, or set '
                    'AMENT_PREFIX_PATH to the prefix that holds it')


def share_directory(package):
    """<prefix>/share/<package> of package_prefix(package)."""
    return package_prefix(package) / 'share' / package


def default_ament_prefix_path():
    """Set AMENT_PREFIX_PATH to the prefix of this install's package when it is unset or
    empty, so that child processes (the bring-up's nodes, `ros2 run`) see the same install;
    MsgsError if this install holds no package (package_prefix)."""
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = str(package_prefix(PACKAGE))
