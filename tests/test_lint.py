"""The linters, as `colcon test` runs them, and the same code style for tools/ and tests/.

Each package's `test/` holds ament_flake8 (pycodestyle and pyflakes, lines under 100) and
ament_pep257 (numpydoc docstrings); this runs them as colcon would (pytest in the package).
"""

import pathlib
import re
import subprocess
import sys

import pytest
from ament_flake8.main import main_with_errors

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


PACKAGES = ('triflex_core', 'triflex_ros', 'triflex_agents', 'triflex_sim', 'triflex_bringup')


@pytest.mark.parametrize('package', PACKAGES)
def test_package_linters_pass_as_colcon_test_runs_them(package):
    where = ROOT / 'ros_ws' / 'src' / package
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', 'test'],
                          cwd=where, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=170)
    assert proc.returncode == 0, proc.stdout[-6000:]
    assert '2 passed' in proc.stdout, proc.stdout[-2000:]
    # colcon test takes its pytest step (not unittest, which finds nothing) only for a
    # package whose setup.py lists pytest in tests_require
    assert "tests_require=['pytest']" in (where / 'setup.py').read_text(encoding='utf-8')


def test_tools_and_tests_keep_the_same_code_style():
    rc, errors = main_with_errors(argv=[str(ROOT / 'tools'), str(ROOT / 'tests')])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)


#: Modules that only the ros2 command line brings (ros2cli's wheels and their pip packages):
#: a user with the PyPI Jazzy wheels and requirements.txt has none of them, yet `.ci/run`
#: installs the CLI into the project's venv, where they would hide a missing dependency (the
#: recorder once needed rosidl_runtime_py, and only CI had it).
CLI_ONLY = ('rosidl_runtime_py', 'ros2cli', 'ros2topic', 'ros2param', 'ros2node', 'ros2service',
            'ros2pkg', 'ros2run', 'ros2interface', 'ros2doctor', 'ros2multicast', 'argcomplete',
            'psutil', 'catkin_pkg', 'rosdistro', 'em')

_BLOCKED_IMPORTS = '''
import importlib, importlib.abc, pkgutil, sys
BLOCKED = set(sys.argv[1].split(','))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ModuleNotFoundError(f'{name} is a ros2 CLI package', name=name)
sys.meta_path.insert(0, Block())
packages = [importlib.import_module(p) for p in sys.argv[2].split(',')]
names = [m.name for p in packages
         for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]
for name in names:
    importlib.import_module(name)
from triflex_ros.interface import TOPIC_TYPES
from triflex_ros.messages import message_class
for t in list(TOPIC_TYPES.values()) + ['visualization_msgs/msg/MarkerArray',
                                        'std_msgs/msg/String', 'rcl_interfaces/msg/Log']:
    message_class(t)
print(len(names), 'modules')
'''


def test_the_code_needs_no_package_that_only_the_ros2_cli_brings():
    """No source file imports one (the nodes, tools, tests), and every module of every package
    imports, and every message type the nodes look up by name resolves, with those modules
    made unimportable in a fresh interpreter."""
    pattern = re.compile(r'^\s*(?:from|import)\s+(' + '|'.join(CLI_ONLY) + r')\b', re.M)
    found = [f'{path.relative_to(ROOT)}: {m.group(0).strip()}'
             for where in ('ros_ws/src', 'tools', 'tests', 'scripts')
             for path in sorted((ROOT / where).rglob('*.py'))
             for m in pattern.finditer(path.read_text(encoding='utf-8'))]
    assert found == []
    proc = subprocess.run([sys.executable, '-c', _BLOCKED_IMPORTS, ','.join(CLI_ONLY),
                           ','.join(PACKAGES)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert int(proc.stdout.split()[-2]) >= 20, proc.stdout


_CORE_WITHOUT_ROS = '''
import importlib, importlib.abc, pkgutil, sys
ROS = ('rclpy', 'rcl_interfaces', 'rosidl', 'rmw', 'ament_index_python', 'launch',
       'builtin_interfaces',
       'triflex_ros', 'triflex_agents', 'triflex_sim', 'triflex_bringup')
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top.startswith(ROS) or top.endswith('_msgs'):
            raise ModuleNotFoundError(f'{name} is ROS', name=name)
sys.meta_path.insert(0, Block())
import triflex_core
names = [m.name for m in pkgutil.walk_packages(triflex_core.__path__, 'triflex_core.')]
for name in names:
    importlib.import_module(name)
print(len(names), 'modules')
'''


def test_the_core_imports_no_ros_at_all():
    """Every module of triflex_core imports in a fresh interpreter where rclpy, every message
    package, the ament index, launch and the other triflex packages cannot be imported: the
    core is plain Python (numpy, scipy, PyYAML)."""
    proc = subprocess.run([sys.executable, '-c', _CORE_WITHOUT_ROS], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert int(proc.stdout.split()[-2]) >= 17, proc.stdout
