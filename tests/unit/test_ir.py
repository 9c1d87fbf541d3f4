"""IR model: table response, geometry of the cone, noise."""
import math

import numpy as np
import pytest

from khepera.services.robot import constants as K
from khepera.sim.arena import arena_from_spec
from khepera.sim.geometry import SegmentSet
from khepera.sim.ir import IrConfig, IrModel
from khepera.sim.world import World

BIG = arena_from_spec({"name": "big", "size": [1.0, 1.0], "start": [0.5, 0.5, 0.0]})


def wall_ahead(gap_mm):
    """A vertical wall at gap_mm in front of the front sensors of a robot at x=0.5 facing +x."""
    x = 0.5 + (K.SENSOR_POSES_MM[2, 0] + gap_mm) / 1000.0
    return SegmentSet(np.array([[x, -1.0, x, 2.0]]))


@pytest.mark.parametrize("value,mm", K.IR_TABLE.tolist())
def test_front_sensors_reproduce_the_table(value, mm):
    ir = IrModel(rng=np.random.default_rng(0))
    reading = ir.read((0.5, 0.5, 0.0), wall_ahead(mm), noise=False)
    assert reading[2] == value and reading[3] == value
    assert reading[6] == 0 and reading[7] == 0  # back sensors see nothing


def test_response_is_monotone_saturates_and_fades():
    ir = IrModel()
    d = np.linspace(0, 200, 401)
    v = ir.response(d)
    assert (np.diff(v) <= 0).all()
    assert v[0] == 1023 and ir.response(5.0) == 1023
    assert ir.response(105.0) == pytest.approx(40.0) and ir.response(110.0) == 0.0


def test_values_rise_as_the_robot_approaches_a_wall():
    w = World(BIG, noise=False)
    readings = []
    for x in np.linspace(0.5, 1.0 - K.BODY_RADIUS - 1e-4, 30):
        w.set_pose(x, 0.5, 0.0)
        readings.append(w.read_proximity()[2])
    assert (np.diff(readings) >= 0).all() and readings[0] == 0 and readings[-1] > 900


def test_each_sensor_sees_its_own_side():
    w = World(BIG, noise=False)
    for i, (_, _, ang) in enumerate(K.SENSOR_POSES_MM):
        heading = math.radians(-ang)  # turn so sensor i points to +x
        w.set_pose(1.0 - 0.045, 0.5, heading)
        prox = w.read_proximity()
        assert prox.argmax() == i or prox[i] == prox.max(), (i, prox)


def test_noise_offsets_and_clamping():
    rng = np.random.default_rng(5)
    ir = IrModel(IrConfig(), rng)
    assert ((ir.offsets >= 0) & (ir.offsets <= 40)).all()
    far = np.array([ir.read((0.5, 0.5, 0.0), wall_ahead(300), noise=True) for _ in range(300)])
    assert far.min() >= 0 and far.max() <= 1023 and far.dtype.kind == "i"
    assert np.abs(far.mean(axis=0) - ir.offsets).max() < 2.0
    near = np.array([ir.read((0.5, 0.5, 0.0), wall_ahead(2), noise=True) for _ in range(50)])
    assert near[:, 2].max() == 1023
    mid = np.array([ir.read((0.5, 0.5, 0.0), wall_ahead(20), noise=True)[2] for _ in range(300)])
    assert mid.std() > 5 and abs(mid.mean() - 450 - ir.offsets[2]) < 5


def test_ambient_is_dark():
    ir = IrModel(rng=np.random.default_rng(1))
    assert (ir.ambient(noise=False) == 500).all()
    amb = ir.ambient(noise=True)
    assert amb.shape == (8,) and np.abs(amb - 500).max() < 40
