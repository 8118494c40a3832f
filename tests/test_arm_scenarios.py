"""Every bundled arm end to end (run_scenario): physics of the recorded trajectory, no torque
saturation, the certified filter safe, and a replay of that robot."""

import base64
import gzip
import json
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from robot_safety.config import load_config
from robot_safety.plants.arm import COULOMB_VELOCITY
from robot_safety.replay import load_replay_trajectory
from robot_safety.robot import ROBOTS, load_arm
from robot_safety.runner import run_scenario

pytestmark = pytest.mark.slow

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
SCENARIOS = {"ur5": "ur5_case2", "xarm7": "xarm7_case2"}


@pytest.fixture(scope="module", params=list(SCENARIOS))
def arm_run(request, tmp_path_factory):
    robot = request.param
    out = tmp_path_factory.mktemp(robot)
    cfg = load_config(SCENARIOS[robot])
    assert cfg.plant == "arm" and cfg.arm.robot == robot
    run_scenario(cfg, ["none", "gpracbf"], out)
    return robot, cfg, json.loads((out / "summary.json").read_text()), out


def test_trajectory_records_the_arm_and_fk_of_q_is_p_tcp(arm_run):
    robot, _, s, out = arm_run
    tr = np.load(out / "gpracbf" / "trajectory.npz")
    assert str(tr["robot"]) == robot and str(tr["frame"]) == ROBOTS[robot].frame
    # the file alone rebuilds the reduced model
    arm = load_arm(str(tr["robot"]), joint_names=[str(j) for j in tr["joint_names"]])
    model, data = arm.model, arm.model.createData()
    fid = arm.frame_id(str(tr["frame"]))
    assert tr["q"].shape == (len(tr["t"]), model.nq)
    for k in range(0, len(tr["t"]), 97):
        pin.framesForwardKinematics(model, data, tr["q"][k])
        # the rebuilt model's forward kinematics against the plant's (another Pinocchio routine
        # on an equal model): products of ~10 placements, within ~gamma_30 of |p| ~ 1 m, 1e-15
        np.testing.assert_allclose(data.oMf[fid].translation, tr["p_tcp"][k], atol=1e-9)


def test_torques_are_contact_plus_friction_along_the_normal(arm_run):
    """RNEA of the recorded motion minus the applied torque and the joint friction is the
    contact wrench ``J_lin^T (-f_c n)``: a pure force along the normal of size ``-f_c``."""
    robot, cfg, _, out = arm_run
    assert cfg.arm.substeps == 1  # one semi-implicit Euler step per sample
    tr = np.load(out / "gpracbf" / "trajectory.npz")
    arm = load_arm(robot)
    model, data = arm.model, arm.model.createData()
    fid = arm.frame_id(ROBOTS[robot].frame)
    err, dt, n = cfg.arm.model_error, cfg.sim.dt, tr["normal"]
    checked = 0
    for k in range(50, len(tr["t"]) - 1, 53):
        q, v = tr["q"][k], tr["v"][k]
        qdd = (tr["v"][k + 1] - v) / dt
        friction = err.viscous_friction * v + err.coulomb_friction * np.tanh(v / COULOMB_VELOCITY)
        tau_ext = pin.rnea(model, data, q, v, qdd) - tr["tau"][k] + friction
        pin.computeJointJacobians(model, data, q)
        jac_lin = pin.getFrameJacobian(model, data, fid, LWA)[:3]
        force, *_ = np.linalg.lstsq(jac_lin.T, tau_ext, rcond=None)
        scale = max(1.0, abs(float(tr["f_true"][k])))
        np.testing.assert_allclose(jac_lin.T @ force, tau_ext, atol=1e-6 * scale)
        np.testing.assert_allclose(force, -tr["f_true"][k] * n, atol=1e-6 * scale)
        checked += tr["f_true"][k] < -1.0
    assert checked > 50  # most samples are in contact


def test_no_saturation_and_the_certified_filter_is_safe(arm_run):
    _, _, s, _ = arm_run
    f = s["filters"]
    assert f["none"]["violations"] > 1000  # the nominal controller does press past the limit
    for e in f.values():
        assert e["torque_saturated_steps"] == 0 and e["position_limit_steps"] == 0
        assert not e["diverged"] and e["contact_made"]
    g = f["gpracbf"]
    assert g["barrier"] == "force_bound" and g["completed"]
    assert g["max_violation_all_episodes_N"] <= 0.1
    assert g["constrained_mean_margin_N"] < 0.5  # and not by keeping far from the limit


def _page_commands(page: str) -> tuple[list[dict], int]:
    block = re.search(r"var REPLAY_STEPS = (\[.*?\n\]);", page, re.S)
    assert block
    steps = json.loads(block.group(1))
    commands = [umsgpack.unpackb(gzip.decompress(base64.b64decode(st[1])) if st[0] == "gz"
                                 else base64.b64decode(st[1]))
                for st in steps if st[0] in ("cmd", "gz")]
    return commands, sum(st[0] == "clone" for st in steps)


def test_replay_draws_that_robot(arm_run):
    """The page holds each of the robot's mesh files once and clones it for every other use."""
    robot, _, s, out = arm_run
    traj = load_replay_trajectory(out / "gpracbf" / "trajectory.npz")
    assert traj.arm.robot == robot
    geoms = traj.arm.visual_model.geometryObjects
    files = {g.meshPath for g in geoms}
    commands, clones = _page_commands((out / "replay.html").read_text(encoding="utf-8"))
    meshes = [c for c in commands if c["type"] == "set_object" and (
        c["object"]["object"]["type"] == "_meshfile_object"
        or any(g.get("type") == "_meshfile" for g in c["object"].get("geometries", [])))]
    n_arms = len(s["filters"])
    assert len(meshes) == len(files)
    assert len(meshes) + clones == n_arms * len(geoms)
