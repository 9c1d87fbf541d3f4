"""Service parameters: one precedence rule (flag > --set > --params > default) per command, the --dump-params
round trip per service, [somq] tables and --set somq.X on top of --config."""

from __future__ import annotations

import tomllib

import pytest
from click.testing import CliRunner

from khepera.services.learner import LearnerConfig, somq_config_of
from khepera.services.somq.map import CONFIGS
from khepera.tools.cli.cli import cli
from khepera.tools.cli.toml_out import dumps

# command (with what it needs to start), parameter, file value, --set value, flag and its value
PRECEDENCE = [
    (["sim"], "rate", 30.0, 40.0, ["--rate", "50"], 50.0),
    (["obstacles"], "front_threshold", 2000, 2500, ["--front-threshold", "2800"], 2800),
    (["goals"], "tolerance", 0.04, 0.05, ["--tolerance", "0.06"], 0.06),
    (["learner"], "learn_steps", 10, 20, ["--learn-steps", "30"], 30),
    (["driver", "--port", "loop://"], "poll_hz", 5.0, 10.0, ["--poll-hz", "15"], 15.0),
    (["odometry"], "wheel_base", 0.05, 0.06, None, None),  # no flags: --set > --params > default
]
SERVICES = ["sim", "obstacles", "goals", "learner", "odometry", ["driver", "--port", "loop://"]]


def dump(*argv: str) -> dict:
    out = CliRunner().invoke(cli, [*argv, "--dump-params"])
    assert out.exit_code == 0, out.output
    return tomllib.loads(out.stdout)


@pytest.mark.parametrize("command, name, in_file, in_set, flag, in_flag", PRECEDENCE, ids=lambda v: str(v))
def test_flag_beats_set_beats_file_beats_default(tmp_path, command, name, in_file, in_set, flag, in_flag):
    f = tmp_path / "p.toml"
    f.write_text(dumps({name: in_file}))
    default = dump(*command)[name]
    assert default not in (in_file, in_set, in_flag)  # control: each layer is visible
    assert dump(*command, "--params", str(f))[name] == in_file
    assert dump(*command, "--params", str(f), "--set", f"{name}={in_set}")[name] == in_set
    if flag:
        assert dump(*command, "--params", str(f), *flag)[name] == in_flag  # the file no longer beats a flag
        assert dump(*command, "--params", str(f), "--set", f"{name}={in_set}", *flag)[name] == in_flag


@pytest.mark.parametrize("command", SERVICES, ids=str)
def test_dump_params_reads_back_to_the_same_parameters(tmp_path, command):
    command = [command] if isinstance(command, str) else command
    first = CliRunner().invoke(cli, [*command, "--dump-params"]).stdout
    f = tmp_path / "p.toml"
    f.write_text(first)
    again = CliRunner().invoke(cli, [*command, "--params", str(f), "--dump-params"])
    assert again.exit_code == 0 and again.stdout == first, again.output


def test_somq_options_from_a_table_and_from_set_make_a_variant(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('algorithm = "paper"\n\n[somq]\nbeta = 0.5\ngamma = 0.3\n')
    params = dump("learner", "--params", str(f), "--set", "somq.gamma=0.2")
    assert params["algorithm"] == "paper" and params["somq"] == {"beta": 0.5, "gamma": 0.2}
    f.write_text(dumps(params))
    assert dump("learner", "--params", str(f)) == params  # the table survives the round trip
    somq = somq_config_of(LearnerConfig(algorithm="paper", somq=(("beta", 0.5), ("gamma", 0.2))))
    assert (somq.beta, somq.gamma, somq.eta_winner) == (0.5, 0.2, CONFIGS["paper"].eta_winner)
    assert somq.name.startswith("paper+") and somq.fingerprint() != CONFIGS["paper"].fingerprint()
    assert somq_config_of(LearnerConfig(algorithm="paper")) is CONFIGS["paper"]  # control: no options, no variant


@pytest.mark.parametrize("argv, needle", [
    (["--set", "somq.nosuch=1"], "unknown somq option"), (["--set", "somq.beta=abc"], "not a float"),
    (["--set", "somq=1"], "somq.OPTION"), (["--set", "somq.beta=nan"], "somq.beta"),
    (["--set", "somq.neighbourhood=bogus"], "neighbourhood"), (["--config", "nosuch"], "unknown learner configuration"),
])
def test_bad_somq_options_are_usage_errors(argv, needle):
    out = CliRunner().invoke(cli, ["learner", *argv, "--dump-params"])
    assert out.exit_code == 2 and needle in out.output, out.output


def test_a_bad_somq_table_is_a_usage_error(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[somq]\nneighbourhood = 3\n")
    out = CliRunner().invoke(cli, ["learner", "--params", str(f), "--dump-params"])
    assert out.exit_code == 2 and "somq.neighbourhood" in out.output, out.output


def test_the_odometry_takes_wall_line_and_calibration_options_as_tables(tmp_path):
    params = dump("odometry", "--set", "wall_lines=true", "--set", "walls.gain=0.3", "--set", "calibration.prior=0.01")
    assert params["walls"] == {"gain": 0.3} and params["calibration"] == {"prior": 0.01}
    f = tmp_path / "p.toml"
    f.write_text(dumps(params))
    assert dump("odometry", "--params", str(f)) == params  # the tables survive the round trip
    assert dump("odometry")["walls"] == {}  # control: no options, empty tables


@pytest.mark.parametrize("argv, needle", [
    (["--set", "walls.nosuch=1"], "unknown walls option"), (["--set", "calibration.prior=abc"], "not a float"),
    (["--set", "calibration.fix=bogus"], "fix"), (["--set", "walls.gain=2"], "gain"),
])
def test_bad_odometry_table_options_are_usage_errors(argv, needle):
    out = CliRunner().invoke(cli, ["odometry", *argv, "--dump-params"])
    assert out.exit_code == 2 and needle in out.output, out.output
