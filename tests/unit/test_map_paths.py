"""srv/save and srv/load name only files inside the learner's map directory."""

from __future__ import annotations

import os

import pytest

from khepera.protocol import LoadRequest, SaveRequest
from khepera.services.node.core import FakeBus, ServiceError
from khepera.services.learner import LearnerConfig, LearnerCore
from khepera.services.map_paths import map_dir_of, resolve_map_file

REFUSED = {  # name: a word of the reason
    "/etc/passwd": "absolute",
    "../outside.npz": "not a file name",
    "sub/../../x.npz": "not a file name",
    "sub/map.npz": "not a file name",
    "..": "not a file name",
    ".": "not a file name",
    "map\0.npz": "NUL",
    "a\\b.npz": "not a file name",
}


@pytest.mark.parametrize("name", list(REFUSED))
def test_paths_are_refused_with_the_reason(name, tmp_path):
    with pytest.raises(ServiceError, match=REFUSED[name]):
        resolve_map_file(name, str(tmp_path))


def test_a_plain_name_lands_in_the_map_directory(tmp_path):
    assert resolve_map_file("run-2.npz", str(tmp_path)) == os.path.join(str(tmp_path), "run-2.npz")


def test_a_symbolic_link_out_of_the_directory_is_refused(tmp_path):
    maps, outside = tmp_path / "maps", tmp_path / "outside"
    maps.mkdir(), outside.mkdir()
    (maps / "escape.npz").symlink_to(outside / "victim.npz")
    (maps / "inside.npz").symlink_to(maps / "real.npz")
    with pytest.raises(ServiceError, match="outside the map directory"):
        resolve_map_file("escape.npz", str(maps))
    assert resolve_map_file("inside.npz", str(maps)).endswith("inside.npz")  # a link that stays inside is fine
    dirlink = tmp_path / "maplink"
    dirlink.symlink_to(maps)  # the map directory itself may be reached through a link
    assert resolve_map_file("x.npz", str(dirlink)) == os.path.join(str(dirlink), "x.npz")


def test_the_map_directory_defaults_to_the_map_files_and_is_required(tmp_path):
    assert map_dir_of("", str(tmp_path / "m.npz")) == str(tmp_path)
    assert map_dir_of(str(tmp_path / "d"), str(tmp_path / "m.npz")) == str(tmp_path / "d")
    assert map_dir_of("", "") == ""
    with pytest.raises(ServiceError, match="no map directory"):
        resolve_map_file("m.npz", "")


def _learner(tmp_path, **kw) -> FakeBus:
    return FakeBus(LearnerCore(LearnerConfig(algorithm="paper", map_path=str(tmp_path / "maps" / "map.npz"), **kw)))


def test_the_learner_refuses_a_save_outside_and_writes_nothing(tmp_path):
    (tmp_path / "maps").mkdir()
    bus = _learner(tmp_path)
    for name in ("../victim.npz", str(tmp_path / "victim.npz"), "victim\0.npz"):
        reply = bus.call(SaveRequest(path=name))
        assert reply["ok"] is False and reply["error"], (name, reply)  # an ok:false reply with the reason
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["maps"]
    assert bus.call(LoadRequest(path="../victim.npz"))["ok"] is False
    assert bus.call(LoadRequest(path="nul\0"))["ok"] is False


def test_the_learner_saves_and_loads_by_name_in_its_map_directory(tmp_path):
    (tmp_path / "maps").mkdir()
    bus = _learner(tmp_path)
    reply = bus.call(SaveRequest(path="copy.npz"))
    assert reply == {"ok": True, "path": str(tmp_path / "maps" / "copy.npz")}
    assert (tmp_path / "maps" / "copy.npz").is_file()
    assert bus.call(LoadRequest(path="copy.npz"))["ok"] is True
    assert bus.call(SaveRequest())["path"] == str(tmp_path / "maps" / "map.npz")  # '' = the --map file


def test_an_explicit_map_dir_replaces_the_default(tmp_path):
    (tmp_path / "maps").mkdir(), (tmp_path / "other").mkdir()
    bus = _learner(tmp_path, map_dir=str(tmp_path / "other"))
    assert bus.call(SaveRequest(path="x.npz"))["path"] == str(tmp_path / "other" / "x.npz")


def test_without_a_map_file_or_directory_names_are_refused(tmp_path):
    bus = FakeBus(LearnerCore(LearnerConfig(algorithm="paper")))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        reply = bus.call(SaveRequest(path="m.npz"))
    finally:
        os.chdir(cwd)
    assert reply["ok"] is False and "no map directory" in reply["error"]
    assert not (tmp_path / "m.npz").exists()
