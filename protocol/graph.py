"""Who publishes, subscribes and serves what: the stack's dataflow, declared once (like dora's ``dataflow.yml``).

Each ``Node`` is one service: the messages it takes (its core's ``inputs``),
the messages it publishes, and the requests it serves. ``tests/unit/test_graph.py``
checks every core against its node (inputs and requests by declaration,
outputs by running the stack on the in-process bus); ``docs/protocol.md``
takes its publisher / subscriber / server columns from here. Every service
also publishes its counters on ``stats/<service>`` once a second (the runner,
not the core), which the table leaves out.
"""

from __future__ import annotations

from dataclasses import dataclass

from khepera.protocol.messages import (
    TOPICS, Encoders, Episode, Goal, LearnerMap, LearnerStep, Message, Obstacle, Odometry, Proximity, SimPose, Stats,
    WheelCommand,
)
from khepera.protocol.requests import GoalRequest, LoadRequest, ParamsRequest, PhaseRequest, Request, ResetRequest, SaveRequest


@dataclass(frozen=True)
class Node:
    name: str
    inputs: tuple[type[Message], ...] = ()
    outputs: tuple[type[Message], ...] = ()
    serves: tuple[type[Request], ...] = ()
    doc: str = ""


GRAPH: tuple[Node, ...] = (
    Node("sim", (WheelCommand,), (Proximity, Encoders, SimPose), (ResetRequest,),
         "the simulator: the robot's keys, plus ground truth"),
    Node("sim-pty", (), (SimPose,), (ResetRequest,),
         "the simulator behind a serial emulation (`khepera sim --pty`): a driver carries the robot's keys"),
    Node("driver", (WheelCommand,), (Proximity, Encoders), (), "the serial link to a real Khepera"),
    Node("odometry", (Encoders, Proximity), (Odometry,), (ResetRequest,),
         "dead reckoning; with `--set wall_lines=true` corrected by the wall lines the side IR follows "
         "(`wheel_calibration=true`: the wheels calibrated from them too)"),
    Node("obstacles", (Proximity,), (Obstacle,), (), "IR sums and the avoidance controller"),
    Node("goals", (Odometry, SimPose, LearnerStep), (Goal, Episode), (GoalRequest,), "the goal manager"),
    Node("learner", (Odometry, Obstacle, Goal), (WheelCommand, LearnerStep, LearnerMap),
         (PhaseRequest, SaveRequest, LoadRequest), "SOM-Q"),
    Node("recorder", tuple(TOPICS), (), (), "MCAP recorder: every key"),
    Node("view", tuple(t for t in TOPICS if t is not Stats), (), (), "the live web page (`khepera view`)"),
    Node("bridge", tuple(t for t in TOPICS if t is not Stats), (), (), "the Foxglove WebSocket bridge (`khepera bridge`)"),
    Node("cli", (LearnerStep, Episode, SimPose, Stats), (WheelCommand,), (),
         "a user's tools: `khepera pub` commands the wheels; `demo`, `ps --stats`, `echo` read"),
)
NODES = {n.name: n for n in GRAPH}
STATS_NOTE = "every service"  # publishers of stats/<service>
RUNNER_SERVES = (ParamsRequest,)  # served by every service's runner, not by its core


def node(name: str) -> Node:
    try:
        return NODES[name]
    except KeyError:
        raise KeyError(f"no service {name!r} in protocol/graph.py (known: {', '.join(NODES)})") from None


def publishers(cls: type[Message]) -> list[str]:
    return [n.name for n in GRAPH if cls in n.outputs]


def subscribers(cls: type[Message], *, recorder: bool = True) -> list[str]:
    return [n.name for n in GRAPH if cls in n.inputs and (recorder or n.name != "recorder")]


def servers(cls: type[Request]) -> list[str]:
    if cls in RUNNER_SERVES:
        return [STATS_NOTE]
    return [n.name for n in GRAPH if cls in n.serves]


def describe_topic(cls: type[Message]) -> str:
    """``publishers → subscribers`` of a topic, for docs/protocol.md."""
    pubs = [STATS_NOTE] if cls is Stats else publishers(cls)
    return f"{', '.join(pubs) or '-'} → {', '.join(subscribers(cls)) or '-'}"
