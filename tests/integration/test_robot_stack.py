"""The driver on the simulator's pty and the sim alone look the same to every subscriber."""

from __future__ import annotations

import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from tests.integration.conftest import Proc, start_up, wait_until

pytestmark = pytest.mark.integration


def _drive_and_watch(endpoint: str, robot_services: tuple[str, ...]) -> dict:
    seen: dict[str, list] = {"prox": [], "enc": [], "pose": [], "enc_encoding": []}
    with Bus(ZenohOptions(connect=(endpoint,))) as bus:
        assert wait_until(lambda: {s for _, s in bus.alive_services(timeout=0.5)} >= set(robot_services), 20.0)
        bus.subscribe(P.Proximity, lambda m, k: seen["prox"].append(m))
        bus.subscribe(P.Encoders, lambda m, k: seen["enc"].append(m))
        bus.subscribe(P.SimPose, lambda m, k: seen["pose"].append(m))
        bus.subscribe_raw(P.key(P.Encoders), lambda k, p, enc, t: seen["enc_encoding"].append(enc))
        assert wait_until(lambda: seen["enc"] and seen["pose"], 10.0)
        start = seen["enc"][-1]
        for _ in range(20):
            bus.publish(P.WheelCommand(stamp=time.time(), left=5, right=5, source="test"))
            time.sleep(0.05)
        stopped = wait_until(lambda: _still_for(seen["enc"], 0.3), 5.0, 0.05)  # the watchdog: the robot stops
        end = stopped or seen["enc"][-1]
        n = len(seen["enc"])
        time.sleep(0.5)  # a window in which it must stay still
        still = seen["enc"][-1] if len(seen["enc"]) > n else end
    seen.update(start=start, end=end, still=still)
    return seen


def _still_for(enc: list, quiet: float):
    """The encoder reading that the last ``quiet`` seconds (by the stamps) all repeat, or None."""
    last = enc[-1] if enc else None
    run = [m for m in enc if last is not None and m.stamp >= last.stamp - quiet]
    same = all((m.left, m.right) == (last.left, last.right) for m in run)
    return last if run and same and last.stamp - run[0].stamp >= quiet - 0.06 else None


def _check(seen: dict) -> None:
    assert seen["prox"] and all(len(m.values) == 8 for m in seen["prox"])
    moved = seen["end"].left - seen["start"].left
    assert moved > 300, f"the wheels turned {moved} pulses for 1 s at 5 units"
    assert abs((seen["end"].right - seen["start"].right) - moved) < 50
    assert seen["still"].left == seen["end"].left, "the watchdog did not stop the wheels"
    assert seen["pose"][-1].x > seen["pose"][0].x + 0.02
    assert set(seen["enc_encoding"]) == {"application/msgpack;khepera.Encoders/1"}


@pytest.mark.parametrize("stack", ["pty+driver", "sim"])
def test_driver_on_pty_and_sim_alone_behave_the_same(stack, tmp_path):
    link = tmp_path / "k1.tty"
    if stack == "sim":
        services = ["sim --realtime --rate 20 --arena open"]
        names = ("sim",)
    else:
        services = [f"sim --pty {link} --arena open", f"driver --port {link}"]
        names = ("sim", "driver")
    up, endpoint = start_up(*services)
    try:
        seen = _drive_and_watch(endpoint, names)
    finally:
        out = up.stop()
    _check(seen)
    if stack != "sim":
        assert "D,0,0 confirmed" in out, out


def test_driver_on_a_missing_port_exits_2():
    code, out = Proc(["driver", "--port", "/dev/does-not-exist-k1", "--wait-for-port", "0"]).wait()
    assert code == 2 and "does-not-exist" in out and "Traceback" not in out
