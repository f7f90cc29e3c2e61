"""Docstrings of this package: ament_pep257 with the numpydoc convention.

Missing docstrings are allowed, as in ament's own convention (D100-D107).
"""

import pathlib

import pytest
from ament_pep257.main import main

PACKAGE = pathlib.Path(__file__).resolve().parents[1]
ARGS = ['--convention', 'numpy',
        '--add-ignore', 'D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    assert main(argv=ARGS + ['--', str(PACKAGE)]) == 0, 'docstring style errors (see the output)'
