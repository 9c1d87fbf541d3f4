"""``khepera demo``'s normal path, as a user runs it: every process, a reached goal, its plots, and a
recording Foxglove opens as it is (json + jsonschema, with the standard Foxglove channels)."""

import json
import subprocess
import sys

import pytest

from tests.unit.test_mcap_foxglove import _check_json, _foxglove_topics

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]


def test_the_demo_reaches_the_goal_and_records_what_foxglove_reads(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", "demo", "-o", str(out), "--router-port", "0",
                           "--quiet-services"], capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    # lockstep: the run is the same on every machine (seed 0, paper arena, graph, 1000 learning steps)
    assert summary["learn_steps"] == 1000 and summary["reached"] and summary["test_contacts"] == 0, summary
    for name in ("fig4_reward.png", "trajectory.png", "proximity.png", "wheels.png"):
        assert (out / name).stat().st_size > 10_000, name
    counts = _check_json(str(out / "run.mcap"))  # every JSON message valid against its channel's schema
    assert counts.get("json", 0) > 5000 and counts.get("msgpack", 0) == 0, counts
    topics = _foxglove_topics(str(out / "run.mcap"))
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate"} <= set(topics.values()), topics


def test_a_demo_whose_learner_refuses_its_map_says_why_even_with_quiet_services(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "map.npz").write_bytes(b"not a map")  # e.g. left in the run directory by another configuration
    proc = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", "demo", "-o", str(out), "--router-port", "0",
                           "--quiet-services"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "refusing the map" in proc.stderr and "a service exited" in proc.stderr, proc.stderr[-3000:]
