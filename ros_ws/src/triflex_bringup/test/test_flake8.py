"""Code style of this package: ament_flake8 (pycodestyle and pyflakes, lines under 100)."""

import pathlib

import pytest
from ament_flake8.main import main_with_errors

PACKAGE = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[str(PACKAGE)])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)
