"""Fixtures shared by the test suite live in tests/conftest.py."""

from tests.conftest import SMALL, angle_close  # noqa: F401  (re-exported for the sim tests)
