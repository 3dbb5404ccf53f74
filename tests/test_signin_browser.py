"""Sign-in and the referee in a real headless Chromium, with tokens configured (issue 12).

The API app runs in uvicorn with a real referee (viser) behind the proxy. A browser that opens /referee/ without a
session is sent to the sign-in page; a camp operator's token does not open the referee; the admin's does, through
the cookie the sign-in page sets (HttpOnly: the page's scripts cannot read it), and viser's websocket connects
through the proxy. The landing page says who is signed in and lets only the admin drive the simulation.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest

from imflysim.runtime import Runtime
from imflysim.settings import Settings
from imflysim.sim.scenarios import validate_scenario
from live_server import CHROMIUM_ARGS, WEBGL_ARGS, chromium_page, free_port, serving

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,  # a real Chromium per test
    pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="needs /usr/bin/chromium"),
]

ADMIN, RED = "browser-admin-tok", "browser-red-tok"
SCENARIO = {
    "name": "signin",
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red"}, {"name": "blue"}],
    "groups": [
        {"name": "r", "count": 2, "model": "F450", "camp": "red", "altitude_m": 20},
        {
            "name": "b",
            "count": 2,
            "model": "F450",
            "camp": "blue",
            "altitude_m": 20,
            "layout": {"center": {"east_m": 30}},
        },
    ],
}


@pytest.fixture
def live(tmp_path) -> Iterator[tuple[str, Runtime]]:
    settings = Settings(
        port=free_port(),
        referee_port=free_port(),
        scenarios_dir=tmp_path,
        mavlink=False,
        admin_token=ADMIN,
        operator_tokens={"red": RED},
    )
    runtime = Runtime(settings, validate_scenario(SCENARIO), speed=1.0)
    try:
        with serving(settings, runtime) as base:
            yield base, runtime
    finally:
        runtime.close()


def _sign_in(page, token: str) -> None:
    page.fill("#token", token)
    page.click("#submit")


def test_sign_in_then_the_referee_through_the_proxy(live):
    base, runtime = live
    with chromium_page({"width": 1280, "height": 800}, CHROMIUM_ARGS + WEBGL_ARGS) as (page, errors):
        page.goto(f"{base}/referee/")
        page.wait_for_url(f"{base}/signin?next=%2Freferee%2F", timeout=20_000)  # the 401 page sends it on
        assert not runtime.referee.server.get_clients(), "nothing reached viser without a session"

        _sign_in(page, RED)  # an operator: signed in, but the referee is the admin's
        page.wait_for_url(f"{base}/referee/", timeout=20_000)
        page.get_by_text("Not for this token").wait_for(timeout=20_000)
        assert "operator of camp red" in page.content()
        assert not runtime.referee.server.get_clients()

        page.goto(f"{base}/signin?next=/referee/")
        page.get_by_text("Signed in as operator of camp red.").wait_for(timeout=20_000)
        _sign_in(page, "not-a-token")
        page.get_by_text("401: the token is not valid").wait_for(timeout=20_000)
        _sign_in(page, ADMIN)
        page.wait_for_url(f"{base}/referee/", timeout=20_000)
        page.get_by_text("IMFlySim referee").first.wait_for(timeout=30_000)
        deadline = time.monotonic() + 30
        while not runtime.referee.server.get_clients():
            assert time.monotonic() < deadline, "the referee page never connected through the proxy"
            time.sleep(0.1)
        assert ADMIN not in page.evaluate("document.cookie"), "the cookie is HttpOnly"

        page.goto(f"{base}/")
        page.get_by_text("Signed in as admin.").wait_for(timeout=20_000)
        start = page.locator('button[data-action="start"]')
        page.wait_for_function("!document.querySelector('button[data-action=\"start\"]').disabled", timeout=20_000)
        start.click()
        deadline = time.monotonic() + 30
        while runtime.runner.state.value != "running":
            assert time.monotonic() < deadline, "the landing page's Start did not start the simulation"
            time.sleep(0.05)
        page.click("#signout")
        page.get_by_text("Not signed in.").wait_for(timeout=20_000)
        page.get_by_text("sign in to see the simulation").wait_for(timeout=20_000)
        assert page.locator('button[data-action="pause"]').is_disabled()
        assert errors == []
