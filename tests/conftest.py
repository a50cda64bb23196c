"""Fixtures every test folder may use: the system Chromium, driven by Playwright, and the
default mission flown once per session (``default_flight``).

The browser is Debian's (``/usr/bin/chromium``; ``.ci/run`` installs it): Playwright's
own browser download does not work here. A test that needs it skips with one line when
it is missing.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from typing import TYPE_CHECKING, Any

import pytest
import pytest_asyncio

from swarm_ctl.view.dashboard.browser import chromium_missing, launch

if TYPE_CHECKING:
    from tests.default_flight import DefaultFlight


@pytest.fixture
def chromium() -> Iterator[None]:
    """Skip (one line) unless the system Chromium and Playwright are there."""
    problem = chromium_missing()
    if problem is not None:
        pytest.skip(problem)
    yield


@pytest_asyncio.fixture
async def browser(chromium: None) -> AsyncIterator[Any]:
    """A headless system Chromium for one test."""
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        b = await launch(p)
        try:
            yield b
        finally:
            await b.close()


@pytest.fixture(scope="session")
def default_flight(tmp_path_factory: pytest.TempPathFactory) -> DefaultFlight:
    """The default mission flown once per session, every viewer attached
    (:mod:`tests.default_flight`)."""
    from tests.default_flight import fly_default

    return fly_default(tmp_path_factory.mktemp("default_flight"))
