"""The linters, as `colcon test` runs them, and the same code style for tools/ and tests/.

Each package's `test/` holds ament_flake8 (pycodestyle and pyflakes, lines under 100) and
ament_pep257 (numpydoc docstrings); this runs them as colcon would (pytest in the package).
"""

import pathlib
import subprocess
import sys

import pytest
from ament_flake8.main import main_with_errors

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(180)


@pytest.mark.parametrize('package', ['triflex_agents', 'triflex_sim'])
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
