"""Joint limits of the compiled model and the numpy fingertip forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.envs.dexterous_env import _action_bounds, validate_action
from tavi.envs.scene import build_model
from tavi.robot import allegro
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW, JOINT_NAMES, JOINT_RANGES, fingertip_positions
from tavi.tasks import make_task

TIP_SITES = ("ff_tip", "mf_tip", "rf_tip", "th_tip")  # index, middle, ring, thumb: fingertip_positions' order


@pytest.fixture(scope="module")
def model():
    return build_model(make_task("peg_insertion"))


def _joint_id(model, name: str) -> int:
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    assert jid >= 0, f"model has no joint {name!r}"
    return jid


def _hand_qpos_adr(model) -> np.ndarray:
    return np.array([model.jnt_qposadr[_joint_id(model, n)] for n in JOINT_NAMES])


# ------------------------------------------------------------------------------------------------------ joint limits
def test_joint_tables_are_consistent():
    assert len(JOINT_NAMES) == 16 and len(set(JOINT_NAMES)) == 16
    assert JOINT_RANGES.shape == (16, 2)
    assert np.all(JOINT_LOW < JOINT_HIGH)


def test_model_joint_ranges_match_allegro_table(model):
    for i, name in enumerate(JOINT_NAMES):
        jid = _joint_id(model, name)
        assert model.jnt_limited[jid], f"{name} is not limited"
        np.testing.assert_allclose(model.jnt_range[jid], JOINT_RANGES[i], atol=1e-9, err_msg=name)


def test_actuator_ctrlranges_match_allegro_table(model):
    # Find each joint's actuator through its transmission, not by name.
    by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)
                if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    for i, name in enumerate(JOINT_NAMES):
        jid = _joint_id(model, name)
        assert jid in by_joint, f"joint {name} has no actuator"
        a = by_joint[jid]
        assert model.actuator_ctrllimited[a], f"actuator of {name} is not ctrl-limited"
        np.testing.assert_allclose(model.actuator_ctrlrange[a], JOINT_RANGES[i], atol=1e-9, err_msg=name)
        # The env writes ctrl[:16] in paper order: actuator k must drive joint k.
        assert a == i, f"actuator {a} drives {name}, expected actuator {i}"


def test_validate_action_clips_joint_targets_to_limits():
    low, high = _action_bounds()
    home = np.array(make_task("peg_insertion").config.home_arm)
    for sign in (+1, -1):
        action = np.concatenate([np.full(16, 10.0 * sign), home])
        out = validate_action(action, low, high)
        expected = JOINT_HIGH if sign > 0 else JOINT_LOW
        np.testing.assert_allclose(out[:16], expected, atol=1e-6)
    inside = (JOINT_LOW + JOINT_HIGH) / 2
    out = validate_action(np.concatenate([inside, home]), low, high)
    np.testing.assert_allclose(out[:16], inside, atol=1e-6)  # in-range targets are passed through unchanged


@pytest.mark.parametrize("sign", [+1, -1])
def test_env_keeps_joints_within_limits_when_commanded_beyond(sign):
    env = TaviEnv("peg_insertion", render_image=False)
    env.reset(seed=0)
    home = np.array(env.config.home_arm)
    action = np.concatenate([np.full(16, 5.0 * sign), home])
    for _ in range(8):
        obs, *_ = env.step(action)
    q = obs["hand_joints"]
    tol = 0.05
    assert np.all(q >= JOINT_LOW - tol) and np.all(q <= JOINT_HIGH + tol), q
    # It really drove the joints towards the commanded side (not just left them at home).
    bound = JOINT_HIGH if sign > 0 else JOINT_LOW
    home_q = np.array(env.config.home_joints)
    assert np.mean(np.abs(q - bound)) < np.mean(np.abs(home_q - bound))


# ----------------------------------------------------------------------------------------------- forward kinematics
def _rot_x(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_fk_middle_finger_straight():
    tips = fingertip_positions(np.zeros(16))
    assert tips.shape == (4, 3)
    expected = np.array([0.0, 0.0, 0.0007 + 0.0164 + 0.054 + 0.0384 + 0.0267])
    np.testing.assert_allclose(tips[1], expected, atol=1e-9)
    np.testing.assert_allclose(expected[2], 0.1362, atol=1e-12)


def test_fk_index_and_ring_straight():
    tips = fingertip_positions(np.zeros(16))
    # Index base: (0, 0.0435, -0.001542), turned by -5 deg about x (quat 0.999048, -0.0436194, 0, 0).
    angle = 2 * math.atan2(-0.0436194, 0.999048)
    assert math.degrees(angle) == pytest.approx(-5.0, abs=1e-3)
    length = 0.0164 + 0.054 + 0.0384 + 0.0267  # 0.1355
    c, s = math.cos(angle), math.sin(angle)
    # R_x(a) (0, 0, L) = (0, -sin(a) L, cos(a) L)
    index = np.array([0.0, 0.0435 - s * length, -0.001542 + c * length])
    np.testing.assert_allclose(tips[0], index, atol=1e-6)
    assert tips[0][1] > 0.0435  # tilted away from the middle finger
    ring = np.array([0.0, -0.0435 + s * length, -0.001542 + c * length])  # mirror image: +5 deg
    np.testing.assert_allclose(tips[2], ring, atol=1e-6)


def test_fk_thumb_straight():
    # Thumb at zero: base (-0.0182, 0.019333, -0.045987), quat (0.477714, -0.521334, -0.521334, -0.477714).
    # The chain's offsets (-0.027, 0.005, 0.0399), (0, 0, 0.0177), (0, 0, 0.0514), (0, 0, 0.0423) add up, in the
    # thumb base frame, to (-0.027, 0.005, 0.1513).
    chain = np.array([-0.027, 0.005, 0.0399 + 0.0177 + 0.0514 + 0.0423])
    base = np.array([-0.0182, 0.019333, -0.045987])
    # By hand, that quaternion is the rotation with columns: thumb x -> (0, sin5, cos5), thumb y -> palm x,
    # thumb z -> (0, cos5, -sin5): the thumb lies along the palm's +y, tilted 5 degrees out of the palm plane.
    c, s = math.cos(math.radians(5)), math.sin(math.radians(5))
    R = np.array([[0.0, 1.0, 0.0], [s, 0.0, c], [c, 0.0, -s]])
    by_hand = base + np.array([chain[1], s * chain[0] + c * chain[2], c * chain[0] - s * chain[2]])
    np.testing.assert_allclose(by_hand, base + R @ chain, atol=1e-12)
    # Second, independent check of the same number with MuJoCo's own quaternion rotation.
    quat = np.array([0.477714, -0.521334, -0.521334, -0.477714])
    rotated = np.zeros(3)
    mujoco.mju_rotVecQuat(rotated, chain, quat / np.linalg.norm(quat))
    np.testing.assert_allclose(by_hand, base + rotated, atol=2e-6)  # the quaternion is given to 6 digits

    tips = fingertip_positions(np.zeros(16))
    np.testing.assert_allclose(tips[3], by_hand, atol=2e-6)


def test_fk_middle_flexed_90_degrees():
    q = np.zeros(16)
    q[5] = math.pi / 2  # middle j1: the chain beyond the proximal joint rotates about +y, so z offsets become +x
    tips = fingertip_positions(q)
    expected = np.array([0.054 + 0.0384 + 0.0267, 0.0, 0.0007 + 0.0164])
    np.testing.assert_allclose(tips[1], expected, atol=1e-9)
    # The other fingers did not move.
    np.testing.assert_allclose(np.delete(tips, 1, axis=0), np.delete(fingertip_positions(np.zeros(16)), 1, axis=0))


def test_fk_batched_shape_and_bad_shape():
    rng = np.random.default_rng(0)
    q = rng.uniform(JOINT_LOW, JOINT_HIGH, size=(2, 3, 16))
    tips = fingertip_positions(q)
    assert tips.shape == (2, 3, 4, 3)
    np.testing.assert_allclose(tips[1, 2], fingertip_positions(q[1, 2]))
    with pytest.raises(ValueError, match="16"):
        fingertip_positions(np.zeros(15))


def _site_in_root_frame(model, data, site: str) -> np.ndarray:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    assert sid >= 0, f"model has no site {site!r}"
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    R = data.xmat[root].reshape(3, 3)
    return R.T @ (data.site_xpos[sid] - data.xpos[root])


def test_fk_matches_mujoco_sites(model):
    data = mujoco.MjData(model)
    adr = _hand_qpos_adr(model)
    root_adr = model.jnt_qposadr[_joint_id(model, "hand_root")]
    rng = np.random.default_rng(1234)
    for _ in range(5):
        q = rng.uniform(JOINT_LOW, JOINT_HIGH)
        mujoco.mj_resetData(model, data)
        quat = rng.normal(size=4)
        data.qpos[root_adr : root_adr + 3] = rng.uniform(-0.2, 0.2, 3) + [0, 0, 0.3]
        data.qpos[root_adr + 3 : root_adr + 7] = quat / np.linalg.norm(quat)
        data.qpos[adr] = q
        mujoco.mj_forward(model, data)
        mj_tips = np.array([_site_in_root_frame(model, data, s) for s in TIP_SITES])
        np.testing.assert_allclose(fingertip_positions(q), mj_tips, atol=1e-5)


def test_tip_sites_are_on_the_distal_links(model):
    for prefix, site in zip(allegro.FINGER_PREFIX.values(), TIP_SITES):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.site_bodyid[sid])
        assert body == f"{prefix}_distal"


# ------------------------------------------------------------------------------------------------------ self contact
def _hand_self_contacts(model, data) -> list[tuple[str, str]]:
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    pairs = []
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if model.body_rootid[b1] == root and model.body_rootid[b2] == root:
            pairs.append((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b1),
                          mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b2)))
    return pairs


@pytest.mark.parametrize(
    "task",
    ["sponge_flipping", "peg_insertion"],
)
def test_home_pose_has_no_hand_self_contact_and_tracks_targets(task):
    env = TaviEnv(task, render_image=False)
    env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(env.target)
    assert _hand_self_contacts(env.model, env.data) == []
    np.testing.assert_allclose(obs["hand_joints"], env.config.home_joints, atol=0.03)


def test_thumb_rotation_range_is_free_of_palm_contact(model):
    data = mujoco.MjData(model)
    adr = _hand_qpos_adr(model)
    hits = []
    for q0 in np.linspace(JOINT_LOW[12], JOINT_HIGH[12], 7):
        mujoco.mj_resetData(model, data)
        data.qpos[adr] = np.clip(0.0, JOINT_LOW, JOINT_HIGH)
        data.qpos[adr[12]] = q0
        mujoco.mj_forward(model, data)
        if _hand_self_contacts(model, data):
            hits.append(round(float(q0), 3))
    assert hits == [], f"hand self-contact at thumb j0 = {hits}"
