"""Every CLI command given a user error: a clear message, a non-zero exit (2 for usage), never a traceback.

Most cases call ``khepera.tools.cli.cli.main(argv)`` in this process (the real exit
codes: ``main`` is what the console script runs), since none of them gets as far
as opening a session; the ones that need a process (no router reachable, the
exit path of a started interpreter) run as subprocesses, two at a time.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import subprocess
import sys
import traceback

import numpy as np
import pytest

from khepera.tools.cli.cli import COMMANDS, main
from tests import reliability
from tests.unit.mcap_synth import record, samples

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Missing, corrupt and good inputs, by name."""
    d = tmp_path_factory.mktemp("cli")
    good = d / "good.mcap"
    record(str(good), samples(40, 20))
    data = good.read_bytes()
    raw = {
        "trunc.mcap": data[: len(data) // 2], "magic.mcap": data[:8], "garbage.mcap": np.random.default_rng(0).bytes(4000),
        "text.mcap": b"hello, not an mcap file\n", "empty.mcap": b"", "corrupt.npz": np.random.default_rng(1).bytes(3000),
        "bad.toml": b"this is = = not toml [\n", "wrongtype.toml": b'rate = "fast"\n', "nan.toml": b"rate = nan\n",
        "unknown.toml": b"nosuch = 3\n", "launch.toml": b"[[service\ncommand = \n", "goals.txt": b"1,2\nnot a goal\n",
        "goals.json": b"[1, 2", "arena.toml": b"walls = [\n", "bad.json5": b"{ not json5 ",
    }
    for name, content in raw.items():
        (d / name).write_bytes(content)
    np.savez(d / "foreign.npz", a=np.zeros(3))
    return {"dir": str(d), "good": str(good), "missing": str(d / "missing.mcap"), "nodir": "/nonexistent-dir-k1/x",
            **{name.replace(".", "_"): str(d / name) for name in [*raw, "foreign.npz"]}}


def run_main(argv: list[str], capsys) -> tuple[int | str, str]:
    """``main(argv)`` in process: (exit code, stdout + stderr); an escaping exception is 'traceback'."""
    capsys.readouterr()
    try:
        main(argv)
        code: int | str = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - exactly what must never happen
        out = capsys.readouterr()
        return "traceback", out.out + out.err + traceback.format_exc()
    out = capsys.readouterr()
    return code, out.out + out.err


def check_cases(cases, capsys, group: str) -> None:
    """Run (argv, code, needle) cases; record the group's outcome; fail listing every miss."""
    misses = []
    for argv, code, needle in cases:
        got, out = run_main(argv, capsys)
        ok = got == code and needle.lower() in out.lower() and "Traceback" not in out and out.strip()
        if not ok:
            misses.append(f"khepera {' '.join(argv)}: exit {got} (want {code}, {needle!r}):\n{out[-800:]}")
    reliability.record("bad input", f"CLI: {group}", f"{len(cases) - len(misses)}/{len(cases)} cases gave a clear "
                       f"message and exit {sorted({c for _, c, _ in cases})}, no traceback",
                       passed=not misses, detail="; ".join(m.splitlines()[0] for m in misses)[:300],
                       claim="every case: its expected exit code and message, no traceback")
    assert not misses, "\n\n".join(misses)


def test_every_command_rejects_an_unknown_option(capsys):
    cases = [([name, "--no-such-option"], 2, "No such option") for name in COMMANDS]
    cases += [(["--no-such-option"], 2, "No such option"), (["nosuchcmd"], 2, "No such command"),
              (["--log-level", "loud", "ps"], 2, "loud")]
    check_cases(cases, capsys, "unknown options and commands")


def test_bad_types_choices_and_missing_arguments(files, capsys):
    cases = [
        (["ps", "--timeout", "abc"], 2, "not a valid float"), (["ps", "--mode", "bogus"], 2, "bogus"),
        (["ps", "--robot", "bad/robot"], 2, "invalid robot name"), (["ps", "--cfg", "nocolon"], 2, "KEY:JSON5VALUE"),
        (["up", "--router-port", "70000"], 2, "70000"), (["up"], 2, "at least one service"), (["up", ""], 2, "empty"),
        (["echo"], 2, "Missing argument 'KEY'"), (["echo", "odometry", "--count", "0"], 2, "range"),
        (["echo", "no/such/key"], 2, "no message is published"), (["pub"], 2, "Missing argument"),
        (["pub", "odometry"], 2, "Missing argument 'FIELDS'"), (["pub", "cmd/wheels", "{}", "--rate", "-1"], 2, "range"),
        (["pub", "no/such/key", "{}"], 2, "no message is published"), (["call"], 2, "Missing argument"),
        (["call", "nosuch"], 2, "is not one of"), (["sim", "--seed", "x"], 2, "not a valid integer"),
        (["sim", "--rate", "0"], 2, "range"), (["sim", "--set", "nokey=1"], 2, "unknown parameter"),
        (["sim", "--set", "rate=abc"], 2, "not a float"), (["sim", "--set", "rate=nan"], 2, "rate"),
        (["sim", "--set", "rate"], 2, "key=value"), (["driver"], 2, "Missing option '--port'"),
        (["driver", "--port", "x", "--wheel-limit", "500"], 2, "range"),
        (["driver", "--port", "x", "--set", "wheel_limit=500", "--wait-for-port", "0"], 2, "wheel_limit"),
        (["odometry", "--set", "wheel_base=wide"], 2, "wheel_base"),
        (["obstacles", "--front-threshold", "abc"], 2, "not a valid integer"),
        (["goals", "--goal", "abc"], 2, "X,Y"), (["goals", "--goal", "1,nan"], 2, "finite"),
        (["goals", "--random"], 2, "--arena"), (["goals", "--at-goal", "bogus"], 2, "bogus"),
        (["learner", "--config", "nosuch"], 2, "unknown learner configuration"),
        (["learner", "--bounds", "1,2,3"], 2, "4 comma-separated"), (["learner", "--learn-steps", "-1"], 2, "range"),
        (["learner", "--phase", "bogus"], 2, "bogus"), (["record"], 2, "Missing argument 'OUT'"),
        (["record", "x.mcap", "--compression", "bogus"], 2, "bogus"), (["record", "x.mcap", "--duration", "0"], 2, "range"),
        (["replay"], 2, "Missing argument"), (["info"], 2, "Missing argument"), (["recover", files["good"]], 2, "Missing argument 'DST'"),
        (["plot"], 2, "Missing argument"), (["demo", "--learn-steps", "0"], 2, "range"),
        (["bench", "--seeds", "0"], 2, "range"), (["bench", "--configs", "nosuch"], 2, "unknown configuration"),
        (["perf", "--only", "bogus"], 2, "bogus"),
        (["show", "nosuch"], 2, "neither a key nor a service"), (["hz", "nosuch"], 2, "known keys"),
        (["bw", "a/**/**"], 2, "not a zenoh key expression"), (["topics", "--duration", "0"], 2, "range"),
        (["echo", "odometry", "--field", "nosuch"], 2, "fields: stamp"), (["pub", "cmd/wheels", "{}", "--rate", "nan"], 2, "finite"),
        (["learner", "--set", "somq.nosuch=1"], 2, "unknown somq option"), (["ps", "--cfg", "nosuch/key:1"], 2, "unknown key"),
    ]
    check_cases(cases, capsys, "wrong arguments (bad type, bad choice, missing required)")


def test_missing_files(files, capsys):
    m, nodir = files["missing"], files["nodir"]
    cases = [(["info", m], 2, "does not exist"), (["recover", m, files["dir"] + "/r.mcap"], 2, "does not exist"),
             (["plot", m], 2, "does not exist"), (["replay", m], 2, "does not exist"),
             (["sim", "--params", m], 2, "does not exist"), (["odometry", "--zenoh-config", m], 2, "does not exist"),
             (["ps", "--zenoh-config", m], 2, "does not exist"), (["router", "--zenoh-config", m], 2, "does not exist"),
             (["up", "-f", m], 2, "does not exist"), (["sim", "--arena", "nosuch"], 2, "no arena 'nosuch'"),
             (["sim", "--arena", m + ".toml"], 2, "no arena"), (["goals", "--goals-file", m], 2, "does not exist"),
             (["goals", "--arena", "nosuch"], 2, "no arena"), (["demo", "--arena", "nosuch"], 2, "no arena"),
             (["plot", files["good"], "--arena", "nosuch", "-o", files["dir"] + "/p"], 2, "no arena"),
             (["learner", "--map", files["dir"]], 2, "is a directory"), (["info", files["dir"]], 2, "is a directory"),
             (["record", nodir + "/x.mcap", "--duration", "1"], 1, "cannot write"),
             (["recover", files["good"], nodir + "/r.mcap"], 1, "cannot write"),
             (["plot", files["good"], "-o", files["good"]], 2, "is a file"),
             (["driver", "--port", "/dev/does-not-exist-k1", "--wait-for-port", "0"], 2, "check --port")]
    check_cases(cases, capsys, "missing files, arenas and directories")


def test_corrupt_inputs(files, capsys):
    f = files
    cases = [(["learner", "--map", f["corrupt_npz"]], 1, "refusing the map"),
             (["learner", "--map", f["foreign_npz"]], 1, "refusing the map"),
             *[([cmd, f[name]], 1, "not an MCAP") for cmd in ("info", "plot", "replay")
               for name in ("garbage_mcap", "text_mcap", "empty_mcap")],
             *[(["recover", f[name], f["dir"] + f"/r-{name}.mcap"], 1, "not an MCAP")
               for name in ("garbage_mcap", "text_mcap", "empty_mcap")],
             (["plot", f["magic_mcap"], "-o", f["dir"] + "/pm"], 1, "nothing to plot"),
             (["plot", f["trunc_mcap"], "-o", f["dir"] + "/pt"], 0, ".png"),  # what survived a crash is plotted
             (["info", f["trunc_mcap"]], 0, "UNFINISHED"),  # a crashed recording is valid input: info says so
             (["recover", f["trunc_mcap"], f["dir"] + "/r-trunc.mcap"], 0, "cut off by a crash"),
             (["sim", "--params", f["bad_toml"]], 2, "Expected"), (["odometry", "--params", f["bad_toml"]], 2, "--params"),
             (["sim", "--params", f["wrongtype_toml"]], 2, "rate"), (["sim", "--params", f["nan_toml"]], 2, "rate"),
             (["sim", "--params", f["unknown_toml"]], 2, "unknown parameter"),
             (["sim", "--arena", f["arena_toml"]], 2, "cannot load the arena"),
             (["goals", "--goals-file", f["goals_txt"]], 2, "not a goal"),
             (["goals", "--goals-file", f["goals_json"]], 2, "Expecting"),
             (["pub", "cmd/wheels", '{"left": 1'], 2, "not JSON"), (["pub", "cmd/wheels", "[1, 2]"], 2, "JSON object"),
             (["pub", "cmd/wheels", '{"left": 1000, "right": 0}'], 2, "outside"),
             (["pub", "cmd/wheels", '{"left": 3.5, "right": 0}'], 2, "expected an int"),
             (["pub", "cmd/wheels", '{"left": NaN, "right": 0}'], 2, "expected an int"),
             (["pub", "odometry", '{"x": NaN, "y": 0, "theta": 0, "v": 0, "omega": 0}'], 2, "finite"),
             (["call", "goal", '{"x": 1'], 2, "Expecting"), (["call", "goal", '{"x": "a", "y": 1}'], 2, "expected a number"),
             (["call", "goal", "[1]"], 2, "expected a map"), (["call", "phase", '{"phase": "sleep"}'], 2, "sleep"),
             (["driver", "--port", "x", "--params", f["wrongtype_toml"], "--wait-for-port", "0"], 2, "unknown parameter"),
             (["bench", "--arenas", "nosuch", "--seeds", "1", "--learn-steps", "1", "--test-steps", "1",
               "--no-baselines", "--no-changing-goals", "--jobs", "1"], 1, "no arena")]
    check_cases(cases, capsys, "corrupt maps, recordings, TOML, JSON and goal files")


def test_up_with_a_malformed_launch_file(files, capsys):
    check_cases([(["up", "-f", files["launch_toml"]], 2, "launch")], capsys, "malformed launch file (up -f)")


def _subprocess(argv: list[str]) -> tuple[list[str], int, str]:
    proc = subprocess.run([sys.executable, "-m", "khepera.tools.cli.cli", *argv], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "KHEPERA_CONNECT": ""})
    return argv, proc.returncode, proc.stdout + proc.stderr


def test_real_processes_without_a_router_and_with_user_errors(files):
    closed = "tcp/127.0.0.1:1"  # a privileged port nothing listens on (a picked free port could be taken meanwhile)
    fast = ("--cfg", "connect/timeout_ms:1000")  # give up connecting after 1 s instead of the default
    cases = {("ps", "--connect", closed): (1, "is a router running"),
             ("echo", "odometry", "--connect", closed, "--timeout", "1"): (1, "is a router running"),
             ("pub", "cmd/wheels", '{"left": 1, "right": 1}', "--connect", closed, "--wait", "0"): (1, "is a router running"),
             ("call", "phase", "{}", "--connect", closed, "--timeout", "1"): (1, "is a router running"),
             ("odometry", "--connect", closed): (1, "is a router running"),
             ("replay", files["good"], "--connect", closed): (1, "is a router running"),
             ("learner", "--map", files["corrupt_npz"]): (1, "refusing the map"),
             ("sim", "--arena", "nosuch"): (2, "no arena"), ("info", files["garbage_mcap"]): (1, "not an MCAP")}
    with cf.ThreadPoolExecutor(2) as pool:
        results = list(pool.map(_subprocess, [list(k) + (list(fast) if closed in k else []) for k in cases]))
    results = [(argv[:-2] if closed in argv else argv, code, out) for argv, code, out in results]
    misses = [f"khepera {' '.join(argv)}: exit {code}:\n{out[-600:]}" for argv, code, out in results
              if code != cases[tuple(argv)][0] or cases[tuple(argv)][1] not in out or "Traceback" in out]
    reliability.record("bad input", "CLI: no router reachable (real processes)",
                       f"{len(cases) - len(misses)}/{len(cases)} processes exited non-zero with one clear line, "
                       "no traceback", passed=not misses,
                       claim="every process: its expected exit code (1 or 2) and message, no traceback")
    assert not misses, "\n\n".join(misses)
