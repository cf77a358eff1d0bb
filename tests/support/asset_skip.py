"""pytest plugin: a test or fixture that raises AssetError (a hand asset absent under
$CROSSHAND_ASSET_ROOT) is skipped with the reason instead of erroring. Only AssetError is turned
into a skip: any other failure of a test that uses assets still fails."""
from __future__ import annotations

import pytest


def _skip_on_missing_asset(outcome) -> None:
    from crosshand.core.errors import AssetError

    if isinstance(outcome.exception, AssetError):
        reason = f"hand asset absent: {outcome.exception}"
        outcome.force_exception(pytest.skip.Exception(reason, _use_item_location=True))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    outcome = yield
    _skip_on_missing_asset(outcome)


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    outcome = yield
    _skip_on_missing_asset(outcome)
