"""The live view in a real browser: Debian's chromium driven by Playwright.

Each test runs a real service (uvicorn in a thread, the Zenoh front end in peer mode on a
loopback port, scouting off) and a robot: a Zenoh session of the test publishing wire frames on
``fcm/<robot>/frame``.  The frames are ``tests/fixtures/person.pcd``'s depth with a colour image
painted at run time: the person's pixels a noisy navy blue, the rest flat grey (clothes to
enrol; nothing derived from a dataset).

Chromium is ``/usr/bin/chromium`` (``.ci/run`` installs Debian's package), launched headless
with the background-networking flags this machine needs; Playwright never downloads a browser.
Without chromium or Playwright the tests skip, unless ``FCM_PEOPLE_REQUIRE_BROWSER=1`` (set by
``.ci/run``) makes that a failure.  Screenshots go to ``test-artifacts/view/`` (git-ignored).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from servers import ThreadServer, copy_models, free_port, peer_settings
from view_frames import human_contour, painted, person_point

from service.app import create_app
from service.zenoh_front import zenoh_config

pytestmark = [pytest.mark.browser, pytest.mark.integration]

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures"
ARTIFACTS = REPO / "test-artifacts" / "view"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
ROBOT = "r1"
WAIT_MS = 15_000


def _require(what: str) -> None:
    if os.environ.get("FCM_PEOPLE_REQUIRE_BROWSER"):
        pytest.fail(f"{what} (FCM_PEOPLE_REQUIRE_BROWSER is set: the browser tests must run)")
    pytest.skip(what)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not (shutil.which(CHROMIUM) or Path(CHROMIUM).exists()):
        _require(f"{CHROMIUM} not found (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _require("playwright is not installed (pip install -e '.[test]')")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@dataclass
class Watched:
    """A page and everything it reported: console errors, uncaught exceptions, failed requests,
    and requests that left the loopback."""

    page: Any
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    outside: list[str] = field(default_factory=list)

    def clean(self) -> None:
        assert not self.page_errors, self.page_errors
        assert not self.console_errors, self.console_errors
        assert not self.failed, self.failed
        assert not self.outside, self.outside

    def screenshot(self, name: str) -> None:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


@pytest.fixture(params=["light"])
def watched(browser: Any, request: pytest.FixtureRequest) -> Iterator[Watched]:
    context = browser.new_context(viewport={"width": 1280, "height": 900}, color_scheme=request.param)
    page = context.new_page()
    seen = Watched(page)

    def route(route: Any) -> None:
        url = route.request.url
        if url.startswith(("http://127.0.0.1:", "ws://127.0.0.1:", "data:", "blob:")):
            route.continue_()
        else:  # no CDN, no font service: the page must not need the internet
            seen.outside.append(url)
            route.abort()

    page.route("**/*", route)
    page.on("console", lambda m: seen.console_errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: seen.page_errors.append(str(e)))
    page.on("requestfailed", lambda r: seen.failed.append(f"{r.url}: {r.failure}"))
    try:
        yield seen
    finally:
        context.close()


# --------------------------------------------------------------------------------------------
# the frames and the robot
# --------------------------------------------------------------------------------------------


class Robot:
    """A Zenoh session publishing frames on ``fcm/<robot>/frame`` to the service's endpoint."""

    def __init__(self, endpoint: str, robot: str = ROBOT) -> None:
        self.session = zenoh.open(zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING))
        self.publisher = self.session.declare_publisher(
            f"fcm/{robot}/frame", congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._wait_matching()

    def _wait_matching(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.publisher.matching_status.matching:
            if time.monotonic() > deadline:
                raise AssertionError("the service's subscriber was not matched")
            time.sleep(0.02)

    def put(self, data: bytes) -> float:
        """Publish; returns the time (``time.monotonic``) just before."""
        start = time.monotonic()
        self.publisher.put(data)
        return start

    def close(self) -> None:
        self.publisher.undeclare()
        self.session.close()


@dataclass
class Service:
    """The service's settings and fixed ports, so that it can be stopped and started again."""

    settings: Any
    port: int
    endpoint: str

    def serve(self) -> ThreadServer:
        return ThreadServer(create_app(self.settings), port=self.port)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/view/"


@pytest.fixture()
def service(tmp_path: Path) -> Service:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = peer_settings(copy_models(tmp_path), endpoint, tmp_path)
    return Service(settings, free_port(), endpoint)


# --------------------------------------------------------------------------------------------
# page helpers
# --------------------------------------------------------------------------------------------


def card(robot: str = ROBOT) -> str:
    return f'article.robot[data-robot="{robot}"]'


def wait_frame(page: Any, frame_id: str, robot: str = ROBOT, timeout_ms: int = WAIT_MS) -> None:
    page.wait_for_function(
        "([sel, id]) => document.querySelector(sel)?.dataset.frameId === id",
        arg=[card(robot), frame_id],
        timeout=timeout_ms,
    )


def canvas_pixel(page: Any, x: float, y: float, robot: str = ROBOT) -> tuple[int, int, int]:
    rgba = page.evaluate(
        """([sel, x, y]) => Array.from(document.querySelector(sel + ' canvas')
              .getContext('2d').getImageData(x, y, 1, 1).data)""",
        [card(robot), round(x), round(y)],
    )
    return int(rgba[0]), int(rgba[1]), int(rgba[2])


def contour_colours(page: Any, contour: np.ndarray, robot: str = ROBOT) -> list[tuple[int, int, int]]:
    """The canvas's colour on every 10th contour point."""
    points = [[int(x), int(y)] for x, y in np.asarray(contour)[::10]]
    rgba = page.evaluate(
        """([sel, points]) => {
             const ctx = document.querySelector(sel + ' canvas').getContext('2d');
             return points.map(([x, y]) => Array.from(ctx.getImageData(x, y, 1, 1).data.slice(0, 3)));
           }""",
        [card(robot), points],
    )
    return [tuple(int(v) for v in c) for c in rgba]  # type: ignore[misc]


def near(colour: tuple[int, int, int], expected: tuple[int, int, int], tolerance: int = 30) -> bool:
    return all(abs(a - b) <= tolerance for a, b in zip(colour, expected, strict=True))


def click_frame(page: Any, x: float, y: float, robot: str = ROBOT) -> None:
    """Click the frame pixel ``(x, y)`` of ``robot``'s canvas (the canvas is scaled by CSS)."""
    canvas = page.locator(f"{card(robot)} canvas")
    box = canvas.bounding_box()
    width, height = page.evaluate("(c) => [c.width, c.height]", canvas.element_handle())
    page.mouse.click(
        box["x"] + (x + 0.5) * box["width"] / width, box["y"] + (y + 0.5) * box["height"] / height
    )


# --------------------------------------------------------------------------------------------
# the tests
# --------------------------------------------------------------------------------------------


def test_page_loads_without_console_errors_and_shows_a_zenoh_frame_within_a_second(
    service: Service, watched: Watched
) -> None:
    from service.core.overlay import COLOURS

    page = watched.page
    with service.serve():
        robot = Robot(service.endpoint)
        try:
            page.goto(service.url)
            page.wait_for_selector('#connection[data-state="live"]', timeout=WAIT_MS)
            assert page.title() == "fcm-people live view"
            lags = []
            for i in range(3):
                start = robot.put(painted(f"f{i}", seed=i))
                wait_frame(page, f"f{i}")
                lags.append(time.monotonic() - start)
            assert max(lags) < 1.0, lags
            # the contour is drawn in the human colour, where ?overlay=png draws it
            colours = contour_colours(page, human_contour())
            assert sum(near(c, COLOURS["human"]) for c in colours) >= 0.6 * len(colours), colours
            button = page.get_by_role("button", name="Enrol as a target")
            assert button.count() == 1 and "#0, person, human" in button.inner_text()
            page.wait_for_function(
                "(sel) => document.querySelector(sel + ' [data-stat=\"rate\"]').textContent.endsWith('/s')",
                arg=card(),
            )
            watched.screenshot("frame")
        finally:
            robot.close()
    watched.clean()


def test_click_a_person_enrols_them_and_the_next_frame_shows_the_match(
    service: Service, watched: Watched
) -> None:
    from service.core.overlay import COLOURS

    page = watched.page
    with service.serve():
        robot = Robot(service.endpoint)
        try:
            page.goto(service.url)
            page.wait_for_selector('#connection[data-state="live"]', timeout=WAIT_MS)
            robot.put(painted("a0"))
            wait_frame(page, "a0")
            click_frame(page, *person_point())
            dialog = page.get_by_role("dialog", name="Search for person #0 of r1")
            dialog.wait_for(timeout=WAIT_MS)
            watched.screenshot("enrol-dialog")
            # the operator takes their time: more frames arrive than the service keeps
            for i in range(12):
                robot.put(painted(f"b{i}", seed=10 + i))
            wait_frame(page, "b11")
            name = page.get_by_role("textbox", name="Name")
            name.fill("alice")
            name.press("Enter")
            page.get_by_role("button", name="Delete target alice").wait_for(timeout=WAIT_MS)
            assert "Enrolled alice" in page.locator("#message").inner_text()
            robot.put(painted("c0", seed=99))
            wait_frame(page, "c0")
            match = page.locator(f'{card()} .domains button[data-kind="target"]')
            assert "alice" in match.inner_text() and "match" in match.inner_text()
            assert "Found: alice" in page.locator(f"{card()} .matches").inner_text()
            colours = contour_colours(page, human_contour())
            assert sum(near(c, COLOURS["target"]) for c in colours) >= 0.6 * len(colours), colours
            watched.screenshot("match")
        finally:
            robot.close()
    watched.clean()


def test_keyboard_only_enrol_and_delete(service: Service, watched: Watched) -> None:
    page = watched.page
    with service.serve():
        robot = Robot(service.endpoint)
        try:
            page.goto(service.url)
            page.wait_for_selector('#connection[data-state="live"]', timeout=WAIT_MS)
            robot.put(painted("k0"))
            wait_frame(page, "k0")
            # the controls are named for screen readers
            page.locator(".settings summary").click()
            assert page.get_by_label("API token").get_attribute("type") == "password"
            for role, name in [
                ("button", "Pause r1"),
                ("img", "Latest frame of r1: 1 domain, 1 person, no target match"),
            ]:
                assert page.get_by_role(role, name=name).count() == 1, (role, name)
            # Pause holds the frame shown (to click someone at leisure); resuming shows the newest
            pause = page.get_by_role("button", name="Pause r1")
            pause.press("Enter")
            assert pause.get_attribute("aria-pressed") == "true"
            robot.put(painted("k1", seed=1))
            time.sleep(0.5)  # a frame shows in ~0.1 s when not paused
            assert page.locator(card()).get_attribute("data-frame-id") == "k0"
            pause.press("Space")
            wait_frame(page, "k1")
            enrol = page.get_by_role("button", name="Enrol as a target")
            for _ in range(40):  # Tab until the person's button has the focus
                page.keyboard.press("Tab")
                if enrol.evaluate("(b) => b === document.activeElement"):
                    break
            else:
                raise AssertionError("the person's enrol button is not reachable with Tab")
            page.keyboard.press("Enter")
            page.get_by_role("dialog").wait_for(timeout=WAIT_MS)
            page.keyboard.type("bob")
            page.keyboard.press("Enter")
            delete = page.get_by_role("button", name="Delete target bob")
            delete.wait_for(timeout=WAIT_MS)
            delete.focus()
            page.keyboard.press("Enter")  # arms the button
            page.get_by_role("button", name="Press again to delete target bob").wait_for()
            page.keyboard.press("Enter")
            page.locator("#no-targets").wait_for(state="visible", timeout=WAIT_MS)
            assert "Deleted target bob" in page.locator("#message").inner_text()
        finally:
            robot.close()
    watched.clean()


@pytest.mark.parametrize("watched", ["dark"], indirect=True)  # and its screenshots show the dark theme
def test_the_page_keeps_working_after_the_service_restarts(service: Service, watched: Watched) -> None:
    page = watched.page
    with service.serve():
        robot = Robot(service.endpoint)
        try:
            page.goto(service.url)
            robot.put(painted("before"))
            wait_frame(page, "before")
        finally:
            robot.close()
    page.wait_for_selector('#connection[data-state="down"]', timeout=WAIT_MS)
    watched.screenshot("service-down")
    with service.serve():
        robot = Robot(service.endpoint)
        try:
            page.wait_for_selector('#connection[data-state="live"]', timeout=WAIT_MS)
            robot.put(painted("after"))
            wait_frame(page, "after")
            watched.screenshot("after-restart")
        finally:
            robot.close()
    # the browser reports the refused reconnections while the service is down; the page's
    # own script raised nothing
    assert not watched.page_errors, watched.page_errors
    assert not watched.outside, watched.outside


def test_docs_work_offline(service: Service, watched: Watched) -> None:
    page = watched.page
    with service.serve():
        base = f"http://127.0.0.1:{service.port}"
        page.goto(f"{base}/docs")
        page.wait_for_selector(".swagger-ui .info .title", timeout=WAIT_MS)
        assert "fcm-people" in page.locator(".swagger-ui .info .title").inner_text()
        page.wait_for_selector(".opblock-summary-path", timeout=WAIT_MS)
        watched.screenshot("docs")
    watched.clean()
