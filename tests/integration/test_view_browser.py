"""``khepera view`` in a real (headless) chromium: the page follows a running stack, and plays a recording.

The page exposes what it drew as ``window.kheperaView``. Control, in the same run: a second view of a robot
name nobody publishes on shows no robot, no neurons and no goal, so the assertions can fail.
"""

from __future__ import annotations

import math

import pytest

from khepera.services.node.zconfig import free_port
from khepera.tools.cli.up import wait_for_port
from tests.integration import browser
from tests.integration.conftest import Proc, wait_until
from tests.unit.mcap_synth import record, samples

pytestmark = pytest.mark.integration
STACK = ("sim --arena paper", "odometry", "obstacles", "goals --arena paper", "learner")


@pytest.fixture(scope="module")
def chromium():
    why = browser.missing()
    if why:
        pytest.fail(f"no browser for the view test: {why}")
    with browser.chromium() as driver:
        yield driver


def _state(driver) -> dict:
    return driver.execute_script("return window.kheperaView") or {}


def _open(driver, port: int) -> None:
    assert wait_for_port("127.0.0.1", port, 30.0), f"nothing listens on the view port {port}"
    driver.get(f"http://127.0.0.1:{port}/")
    assert wait_until(lambda: _state(driver).get("connected"), 20.0), "the page did not connect its WebSocket"


def test_live_page_follows_the_robot_and_shows_the_map(chromium):
    router, http, ghost = free_port(), free_port(), free_port()
    up = Proc(["up", *STACK, "--view", "--http", f"127.0.0.1:{http}", "--router-port", str(router)])
    control = None
    try:
        _open(chromium, http)
        first = wait_until(lambda: _state(chromium).get("robot"), 60.0)
        assert first, f"no robot pose on the page: {_state(chromium)}"
        moved = wait_until(lambda: math.dist((first["x"], first["y"]), (_state(chromium)["robot"]["x"],
                                                                         _state(chromium)["robot"]["y"])) > 0.01, 60.0)
        assert moved, f"the robot did not move on the page: {first} then {_state(chromium)['robot']}"
        assert wait_until(lambda: _state(chromium).get("neurons", 0) > 0, 30.0), "no neurons drawn"
        assert wait_until(lambda: _state(chromium).get("goalDrawn"), 30.0), "no goal drawn"
        live = _state(chromium)
        assert live["arena"] == "paper" and live["step"] is not None and live["wheels"] is not None
        canvas = chromium.find_element("id", "arena")
        assert int(canvas.get_attribute("data-neurons")) > 0 and canvas.get_attribute("data-goal-drawn") == "true"
        chromium.save_screenshot(browser.artifact("view.png"))
        control = Proc(["view", "--connect", f"tcp/127.0.0.1:{router}", "--robot", "ghost", "--http",
                        f"127.0.0.1:{ghost}"])
        _open(chromium, ghost)
        assert wait_until(lambda: _state(chromium).get("frames", 0) > 5, 20.0)
        empty = _state(chromium)
        assert empty["robot"] is None and empty["neurons"] == 0 and not empty["goalDrawn"], empty
    finally:
        if control:
            control.stop()
        out = up.stop()
    assert "Traceback" not in out, out


def test_a_recording_plays_with_the_slider_and_play_button(chromium, tmp_path):
    path = str(tmp_path / "run.mcap")
    record(path, samples())
    http = free_port()
    view = Proc(["view", path, "--http", f"127.0.0.1:{http}"])
    try:
        _open(chromium, http)
        assert wait_until(lambda: _state(chromium).get("mode") == "replay" and _state(chromium).get("robot"), 20.0)
        at_start = _state(chromium)
        assert at_start["step"] in (None, 0) and at_start["phase"] in (None, "learn"), at_start  # the first instant
        chromium.execute_script("document.getElementById('speed').value = '30'")
        chromium.find_element("id", "play").click()
        assert wait_until(lambda: _state(chromium).get("phase") == "test", 20.0), _state(chromium)
        played = _state(chromium)
        assert played["robot"] != at_start["robot"] and played["goalDrawn"]
        chromium.save_screenshot(browser.artifact("view_replay.png"))
    finally:
        out = view.stop()
    assert "Traceback" not in out, out

