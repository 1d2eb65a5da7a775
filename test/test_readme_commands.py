"""Every command of README's tour and of doc/getting_started.md names an installed tool and
options that tool has (its --help), and every scenario it names exists; the commands
themselves are run by the runner, graph, campaign, tune and compare tests."""
from functools import cache
from pathlib import Path
import re
import shlex
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = (ROOT / 'README.md', ROOT / 'doc' / 'getting_started.md')
TOOLS = {'vr_uav_offline': 'vr_uav_control.offline', 'vr_uav_bringup': 'vr_uav_control.bringup',
         'vr_uav_analyze': 'vr_uav_control.analyze', 'vr_uav_campaign': 'vr_uav_control.campaign',
         'vr_uav_tune': 'vr_uav_control.tune', 'vr_uav_compare': 'vr_uav_control.compare'}


def commands():
    """(page, tool, words) of every `.venv/bin/<tool> ...` line of the pages' bash blocks,
    continuation lines joined."""
    found = []
    for page in PAGES:
        blocks = re.findall(r'```bash\n(.*?)```', page.read_text(encoding='utf-8'), re.S)
        for block in blocks:
            for line in block.replace('\\\n', ' ').splitlines():
                if not line.startswith('.venv/bin/vr_uav_'):
                    continue
                words = shlex.split(line.split(' #')[0].replace('$(seq 0.25 0.05 3)', '1'))
                words = [word for word in words if word != '&']
                found.append((page.name, words[0].rsplit('/', 1)[1], words[1:]))
    return found


@cache
def tool_options(tool):
    """The --options a tool's --help lists."""
    text = subprocess.run([sys.executable, '-m', TOOLS[tool], '--help'], capture_output=True,
                          text=True, check=True, timeout=120).stdout
    return frozenset(re.findall(r'--[a-z][a-z-]*', text))


def test_the_pages_have_a_tour():
    tools = {tool for _, tool, _ in commands()}
    assert tools == set(TOOLS)


@pytest.mark.parametrize('page, tool, words', commands())
def test_a_tour_command_uses_options_its_tool_has(page, tool, words):
    assert (ROOT / 'setup.py').read_text(encoding='utf-8').count(f"'{tool}'") == 1
    options = tool_options(tool)
    used = {word for word in words if word.startswith('--')}
    assert used <= options, f'{page}: {tool} has no {sorted(used - options)}'
    if '--scenario' in words:
        scenario = words[words.index('--scenario') + 1]
        assert (ROOT / 'config' / 'scenarios' / f'{scenario}.yaml').is_file()
