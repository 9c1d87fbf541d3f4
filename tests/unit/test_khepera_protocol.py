"""Khepera I protocol handler over a World, with a fake clock."""
import pytest

from khepera.services.robot import constants as K
from khepera.sim.arena import arena_from_spec, load_arena
from khepera.sim.khepera_protocol import NOT_FOUND, PROTOCOL_ERROR, KheperaProtocol
from khepera.sim.world import World

BIG = arena_from_spec({"name": "big", "size": [2.0, 2.0], "start": [1.0, 1.0, 0.0]})


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def rig():
    clock = Clock()
    world = World(BIG, noise=False, wheel_limit=127)
    return KheperaProtocol(world, clock=clock), world, clock


def test_version_and_terminators(rig):
    proto, _, _ = rig
    assert proto.handle(b"B\n") == b"b,5.02,5.01\r\n"
    assert proto.handle(b"B\r") == b"b,5.02,5.01\r\n"
    assert proto.handle(b"B\r\n") == b"b,5.02,5.01\r\n"
    assert proto.handle(b"B") == b"b,5.02,5.01\r\n"
    assert proto.handle(b"\r\n") == b""


def test_errors(rig):
    proto, _, _ = rig
    assert proto.handle(b"X\n") == NOT_FOUND == b"Command not found\r\n"
    assert proto.handle(b"restart\n") == NOT_FOUND
    assert proto.handle(b"\xff\xfe\n") == NOT_FOUND
    assert proto.handle(b"Dx\n") == NOT_FOUND
    assert proto.handle(b"D,1\n") == PROTOCOL_ERROR == b"z,Protocol error\r\n"
    assert proto.handle(b"D,1,2,3\n") == PROTOCOL_ERROR
    assert proto.handle(b"D,a,b\n") == PROTOCOL_ERROR
    assert proto.handle(b"N,1\n") == PROTOCOL_ERROR
    assert proto.handle(b"L,3,1\n") == PROTOCOL_ERROR


def test_speeds_move_the_robot_with_wall_time(rig):
    proto, world, clock = rig
    assert proto.handle(b"D,10,10\n") == b"d\r\n"
    assert proto.handle(b"E\n") == b"e,10,10\r\n"
    clock.t += 0.5
    assert proto.handle(b"H\n") == b"h,500,500\r\n"
    assert world.pose[0] == pytest.approx(1.0 + 500 * K.METRES_PER_PULSE)
    clock.t += 0.005  # half a tick is kept for later
    assert proto.handle(b"H\n") == b"h,500,500\r\n"
    clock.t += 0.005
    assert proto.handle(b"H\n") == b"h,510,510\r\n"


def test_speed_clamp_and_world_limit():
    proto = KheperaProtocol(World(BIG, noise=False, wheel_limit=10), clock=None)
    proto.handle(b"D,500,-500\n")
    assert proto.handle(b"E\n") == b"e,10,-10\r\n"
    proto = KheperaProtocol(World(BIG, noise=False, wheel_limit=500), clock=None)
    proto.handle(b"D,500,-500\n")
    assert proto.handle(b"E\n") == b"e,127,-127\r\n"


def test_counters_set_and_read(rig):
    proto, _, _ = rig
    assert proto.handle(b"G,100,-200\n") == b"g\r\n"
    assert proto.handle(b"H\n") == b"h,100,-200\r\n"
    proto.handle(b"G,2147483647,-2147483648\n")
    assert proto.handle(b"H\n") == b"h,2147483647,-2147483648\r\n"
    proto.handle(b"G,2147483648,0\n")
    assert proto.handle(b"H\n") == b"h,-2147483648,0\r\n"


def test_proximity_and_ambient(rig):
    proto, _, _ = rig
    reply = proto.handle(b"N\n")
    assert reply.startswith(b"n,") and reply.endswith(b"\r\n")
    assert [int(v) for v in reply[2:-2].split(b",")] == [0] * 8
    reply = proto.handle(b"O\n")
    assert [int(v) for v in reply[2:-2].split(b",")] == [500] * 8


def test_leds(rig):
    proto, _, _ = rig
    assert proto.handle(b"L,0,1\n") == b"l\r\n"
    proto.handle(b"L,1,2\n")
    assert proto.leds == [1, 1]
    proto.handle(b"L,1,2\n")
    assert proto.leds == [1, 0]


def test_status_shows_a_blocked_wheel():
    clock = Clock()
    world = World(load_arena("open"), noise=False, wheel_limit=127)
    world.reset((0.30 - K.BODY_RADIUS - 0.0005, 0.15, 0.0))
    proto = KheperaProtocol(world, clock=clock)
    proto.handle(b"D,20,20\n")
    clock.t += 0.2
    fields = [int(v) for v in proto.handle(b"K\n")[2:-2].split(b",")]
    assert fields[1] == 1 and fields[4] == 1  # speed mode
    assert fields[2] > 10 and fields[5] > 10  # most of the rotation is lost


def test_position_mode_reaches_the_target(rig):
    proto, world, clock = rig
    assert proto.handle(b"J,10,64,10,64\n") == b"j\r\n"
    assert proto.handle(b"C,300,-300\n") == b"c\r\n"
    clock.t += 0.1
    assert proto.handle(b"K\n") == b"k,0,0,200,0,0,-200\r\n"
    clock.t += 1.0
    assert proto.handle(b"H\n") == b"h,300,-300\r\n"
    assert proto.handle(b"K\n") == b"k,1,0,0,1,0,0\r\n"
    assert proto.handle(b"D,0,0\n") == b"d\r\n"
    assert proto.handle(b"K\n").startswith(b"k,1,1,0,1,1,0")


def test_pid_commands_are_accepted(rig):
    proto, _, _ = rig
    assert proto.handle(b"A,3800,800,100\n") == b"a\r\n"
    assert proto.handle(b"F,3000,20,4000\n") == b"f\r\n"
    assert proto.handle(b"A,1,2\n") == PROTOCOL_ERROR
