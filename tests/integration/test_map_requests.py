"""srv/save and srv/load through a real learner: names outside its map directory are refused in one reply."""

from __future__ import annotations

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from tests.integration.conftest import wait_until

pytestmark = pytest.mark.integration


def test_paths_outside_the_map_directory_are_refused_without_a_traceback(spawn, zopts, tmp_path):
    maps, outside = tmp_path / "maps", tmp_path / "outside"
    maps.mkdir(), outside.mkdir()
    (maps / "link.npz").symlink_to(outside / "victim.npz")
    learner = spawn("learner", "--wait", "--config", "paper", "--map-dir", str(maps))
    names = ["bad\0name.npz", str(outside / "victim.npz"), "../outside/victim.npz", "link.npz"]
    with Bus(zopts) as bus:
        assert wait_until(lambda: ("k1", "learner") in bus.alive_services(timeout=0.5), 20.0), learner.stop()
        refused = {name: bus.call(P.SaveRequest(path=name)) for name in names}
        refused["load ../outside"] = bus.call(P.LoadRequest(path="../outside/victim.npz"))
        saved = bus.call(P.SaveRequest(path="ok.npz"))  # the control
    log = learner.stop()
    assert all(len(r) == 1 and r[0]["ok"] is False and r[0]["error"] for r in refused.values()), refused
    assert "NUL" in refused["bad\0name.npz"][0]["error"]
    assert "internal error" not in str(refused) and "Traceback" not in log, log
    assert list(outside.iterdir()) == []  # nothing written outside, not even through the link
    assert saved[0]["ok"] and (maps / "ok.npz").is_file(), saved
