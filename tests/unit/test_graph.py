"""The declared dataflow (protocol/graph.py) against the cores: inputs, requests served, messages published."""
from collections import defaultdict

import pytest

from khepera import protocol as P
from khepera.protocol.graph import GRAPH, NODES, RUNNER_SERVES, Node, node
from khepera.services.robot.link import DriverConfig
from khepera.services.driver import DriverCore
from khepera.services.goals import GoalCore
from khepera.services.learner import LearnerCore
from khepera.services.obstacles import ObstacleCore
from khepera.services.odometry import OdometryCore
from khepera.sim.arena import load_arena
from khepera.sim.khepera_protocol import KheperaProtocol
from khepera.sim.pty_service import PtySimCore
from khepera.sim.service import SimConfig, SimCore
from khepera.sim.world import World
from khepera.tools.bench.episode import run_learning, run_test
from khepera.tools.bench.runs import Task, build_stack


def declared_mismatches(core, n: Node) -> list[str]:
    """What a core takes or serves that its node does not declare, and the reverse."""
    problems = []
    if set(core.inputs) != set(n.inputs):
        problems.append(f"{n.name}: core inputs {sorted(c.__name__ for c in core.inputs)} "
                        f"!= declared {sorted(c.__name__ for c in n.inputs)}")
    if set(core.requests()) != set(n.serves):
        problems.append(f"{n.name}: core serves {sorted(c.__name__ for c in core.requests())} "
                        f"!= declared {sorted(c.__name__ for c in n.serves)}")
    return problems


def cores():
    world = World(load_arena("open"), seed=0)
    return {
        "sim": SimCore(SimConfig(arena="open")), "sim-pty": PtySimCore(SimConfig(arena="open"), KheperaProtocol(world)),
        "driver": DriverCore(DriverConfig(port="loop://"), link=object()), "odometry": OdometryCore(), "obstacles": ObstacleCore(),
        "goals": GoalCore(), "learner": LearnerCore(),
    }


@pytest.mark.parametrize("name", ["sim", "sim-pty", "driver", "odometry", "obstacles", "goals", "learner"])
def test_core_inputs_and_requests_are_the_declared_ones(name):
    core = cores()[name]
    assert core.name == name.split("-")[0]
    assert declared_mismatches(core, node(name)) == []


def test_a_core_that_takes_an_undeclared_input_is_caught():
    """Positive control: the check reports a core whose node leaves an input out."""
    wrong = Node("odometry", inputs=(), outputs=(P.Odometry,), serves=(P.ResetRequest,))
    assert declared_mismatches(OdometryCore(), wrong) and not declared_mismatches(OdometryCore(), node("odometry"))


def test_published_messages_are_the_declared_outputs():
    """The five cores the stack runs, on the in-process bus for a learning and a test phase."""
    stack = build_stack(Task("fixed", "open", "graph", 0, 150, 120), map_period=1.0)  # learner/map as in a stack
    seen = defaultdict(set)
    stack.bus.taps.append(lambda msg, source: seen[source].add(type(msg)))
    run_learning(stack, 150)
    run_test(stack, stack.arena.goal, 120)
    for name in ("sim", "odometry", "obstacles", "goals", "learner"):
        assert seen[name] == set(node(name).outputs), name
    pty = cores()["sim-pty"]
    assert {type(m) for m in pty.on_tick(0.0)} == set(node("sim-pty").outputs)


def test_every_topic_has_a_publisher_and_every_request_a_server():
    published = {cls for n in GRAPH for cls in n.outputs} | {P.Stats}
    assert set(P.TOPICS) <= published
    assert set(P.REQUESTS) <= {cls for n in GRAPH for cls in n.serves} | set(RUNNER_SERVES)  # srv/params: the runner
    assert len(NODES) == len(GRAPH)
