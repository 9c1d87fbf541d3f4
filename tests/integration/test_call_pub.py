"""``call`` names who answered and flags two answers under one service name; ``pub`` refuses absurd rates
and numbers its messages under a source unique to the process."""

from __future__ import annotations

import json

import pytest

from khepera.tools.cli.cli import main
from tests.integration.conftest import wait_until

pytestmark = pytest.mark.integration


def _alive(spawn, *services):
    def up():
        code, out = spawn("ps", "--timeout", "0.5").wait()
        return code == 0 and all(s in out for s in services)

    assert wait_until(up, 20.0, 0.2), f"{services} never came up"


def test_call_shows_the_service_and_flags_a_second_answer_under_the_same_name(spawn):
    spawn("odometry")
    _alive(spawn, "odometry")
    code, out = spawn("call", "reset", "--timeout", "2").wait()
    assert code == 0, out  # control: one odometry, one answer, no warning
    assert out.startswith("odometry (") and '"service": "odometry"' in out and "warning" not in out
    spawn("odometry")  # a second copy (or an impostor) under the same name
    assert wait_until(lambda: spawn("call", "reset", "--timeout", "2").wait()[1].count("odometry (") == 2, 20.0, 0.2)
    code, out = spawn("call", "reset", "--timeout", "2").wait()
    assert code == 1 and "warning: 2 answers claim to be 'odometry'" in out, out


def test_two_pubs_default_to_different_sources(spawn):
    echo = spawn("echo", "cmd/wheels", "--json", "--count", "40")
    for _ in range(2):
        spawn("pub", "cmd/wheels", '{"left": 0, "right": 0}', "--rate", "20", "--count", "200")
    code, out = echo.wait(timeout=30)
    assert code == 0, out
    sources = {json.loads(line)["source"] for line in out.splitlines() if line.startswith("{")}
    assert len(sources) == 2 and all(s.startswith("user-") for s in sources), sources


@pytest.mark.parametrize("argv", [["--rate", "nan"], ["--rate", "inf"], ["--rate", "1e9"], ["--count", "1000000000000"],
                                  ["--wait", "nan"]])
def test_pub_refuses_non_finite_and_absurd_rates_and_counts(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["pub", "cmd/wheels", '{"left": 0, "right": 0}', *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and argv[0] in err, err


def test_srv_params_returns_each_running_services_effective_parameters(spawn, tmp_path):
    f = tmp_path / "o.toml"
    f.write_text("front_threshold = 2000\ncruise = 4.0\n")
    spawn("obstacles", "--params", str(f), "--front-threshold", "2800")
    spawn("learner", "--config", "paper", "--set", "somq.beta=0.5", "--wait")
    _alive(spawn, "obstacles", "learner")
    code, out = spawn("call", "params", "--timeout", "2").wait()
    assert code == 0, out
    replies = {line.split(" ", 1)[0]: json.loads(line.split(": ", 1)[1]) for line in out.splitlines() if ": {" in line}
    assert replies["obstacles"]["params"]["front_threshold"] == 2800  # the flag beat the file
    assert replies["obstacles"]["params"]["cruise"] == 4.0
    assert replies["learner"]["params"]["algorithm"] == "paper" and replies["learner"]["params"]["somq"] == {"beta": 0.5}
