"""Forward-kinematics task maps from Drake: J and Jdot*v against finite
differences, and the robot model's dynamics against Drake's own."""


import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from drake_pbds.scenario.config import ScenarioConfig
from drake_pbds.scenario.diagram import make_plant
from drake_pbds.core.robot import RobotModel, ToolAxisAlignment, ToolPosition
from drake_pbds.core.models import ModelError
from drake_pbds.core import Euclidean, Sphere


@pytest.fixture(scope="module")
def model():
    plant = MultibodyPlant(0.0)
    make_plant(ScenarioConfig(), plant, payload=False)
    return RobotModel(plant, "iiwa_link_7", [0.0, 0.0, 0.1])


def _root_state(model, q, v, ws=None):
    """The configuration-space state a tree hands to the maps out of it: the
    robot's workspace rides on the root state."""
    st = Euclidean(model.nq).state(q, v)
    st.robot = model.workspace() if ws is None else ws
    st.robot.set_state(q, v)
    return st


def _fd_check(task_map, q, v, h=1e-6):
    ws = task_map.model.workspace()  # one workspace, re-set at every state

    def ev(qq, vv):
        return task_map.evaluate(_root_state(task_map.model, qq, vv, ws))

    y, J, jdv, _ = ev(q, v)
    y, J, jdv = np.array(y), np.array(J), np.array(jdv)
    J_fd = np.column_stack([(ev(q + h * e, v)[0] - ev(q - h * e, v)[0]) / (2 * h)
                            for e in np.eye(q.size)])
    jdv_fd = (ev(q + h * v, v)[1] @ v - ev(q - h * v, v)[1] @ v) / (2 * h)
    assert np.linalg.norm(J - J_fd) <= 1e-6 * np.linalg.norm(J)
    assert np.linalg.norm(jdv - jdv_fd) <= 1e-6 * max(np.linalg.norm(jdv), 1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_tool_position_jacobian_and_bias(model, seed):
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-1.5, 1.5, 7), rng.uniform(-1, 1, 7)
    _fd_check(ToolPosition(model), q, v)


@pytest.mark.parametrize("seed", range(4))
def test_tool_axis_alignment_jacobian_and_bias(model, seed):
    rng = np.random.default_rng(10 + seed)
    q, v = rng.uniform(-1.5, 1.5, 7), rng.uniform(-1, 1, 7)
    sphere = Sphere([0.7, 0.0, 0.5], 0.3)
    _fd_check(ToolAxisAlignment(model, sphere.center), q, v)


def test_tool_axis_alignment_vanishes_when_pointing_at_centre(model):
    q, v = np.array([0.3, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]), np.zeros(7)
    ws = model.workspace()
    ws.set_state(q, v)
    k = ws.tool()
    centre = k.p + 0.3 * k.R[:, 2]  # a sphere whose centre lies on the tool axis
    e = ToolAxisAlignment(model, Sphere(centre, 0.3).center).evaluate(
        _root_state(model, q, v))[0]
    assert np.linalg.norm(e) < 1e-12


def test_dynamics_match_drake_inverse_dynamics(model):
    from pydrake.multibody.tree import MultibodyForces

    rng = np.random.default_rng(3)
    q, v, vdot = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 7)
    ws = model.workspace()
    ws.set_state(q, v)
    M, h = ws.dynamics()
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(ctx, forces)
    tau = plant.CalcInverseDynamics(ctx, vdot, forces)
    assert np.allclose(M @ vdot + h, tau, rtol=1e-10, atol=1e-9)


def test_controller_mass_scale_scales_gravity_torque():
    plant = MultibodyPlant(0.0)
    make_plant(ScenarioConfig(), plant, payload=False)
    q = np.array([0.3, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])
    g = []
    for s in (1.0, 1.2):
        m = RobotModel(plant, "iiwa_link_7", [0, 0, 0.1], mass_scale=s)
        ws = m.workspace()
        ws.set_state(q, np.zeros(7))
        g.append(ws.gravity_torque())
    assert np.allclose(g[1], 1.2 * g[0], rtol=1e-9, atol=1e-9)


def test_missing_models_dir_is_named(monkeypatch, tmp_path):
    monkeypatch.setenv("DRAKE_PBDS_MODELS_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(ModelError, match="DRAKE_PBDS_MODELS_DIR"):
        make_plant(ScenarioConfig(), MultibodyPlant(0.0), payload=False)
