"""Record each property's tally (examples run, filtered, excluded) on its test report."""

from __future__ import annotations

import pytest

from tests.properties import PROFILE, TALLY


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    TALLY.reset()
    yield
    item.user_properties.append(("profile", PROFILE))
    item.user_properties.append(("examples", TALLY.examples))
    item.user_properties.append(("filtered", TALLY.filtered))
    item.user_properties.append(("excluded", dict(TALLY.excluded)))
