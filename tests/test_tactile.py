"""Tactile pads: a probe pressed onto one pad shows up on that pad only, with the documented axes and taxel order.

The probe is a small sphere on three world-aligned slide joints (it cannot roll, so friction holds it against a
tangential push), with gravity compensation. A known force, expressed in the pressed pad's sensor-site frame and
re-expressed every step as the finger yields a little, is applied with ``xfrc_applied``; at equilibrium the contact
force on the pad equals that force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs.scene import TIMESTEP
from tavi.robot import allegro
from tavi.robot.model import PAD_SITE_DEPTH, TIP_RADIUS, hand_mjcf
from tavi.robot.tactile import NUM_PADS, PAD_NAMES, PADS, TACTILE_SHAPE, raw_to_pad_frame, read_tactile

PROBE_RADIUS = 0.004
GAP = 0.001  # probe starts this far outside the pad surface
SETTLE_S = 0.5
SHEAR_AFTER_S = 0.1
#: Fingers slightly flexed, thumb rotated fully under the palm: a pose with no self-contact.
REST_JOINTS = np.array([0.0, 0.2, 0.2, 0.2] * 3 + [1.396, 0.3, 0.3, 0.3])
PALM_POS = (0.0, 0.0, 0.3)

PRESSED_PADS = [
    "index_proximal",
    "index_medial",
    "index_distal",
    "index_tip",
    "thumb_medial",
    "thumb_distal",
    "thumb_tip",
    "ring_distal",
    "middle_tip",
]


def _probe_scene_xml() -> str:
    h = hand_mjcf(PALM_POS)
    return f"""<mujoco model="tactile_probe">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <extension><plugin plugin="mujoco.sensor.touch_grid"/></extension>
  <default>{h.default}</default>
  <worldbody>
    {h.worldbody}
    <body name="probe" pos="0 0 0" gravcomp="1">
      <joint name="probe_x" type="slide" axis="1 0 0" damping="0.2"/>
      <joint name="probe_y" type="slide" axis="0 1 0" damping="0.2"/>
      <joint name="probe_z" type="slide" axis="0 0 1" damping="0.2"/>
      <geom name="probe" type="sphere" size="{PROBE_RADIUS}" mass="0.01" friction="1 0.01 0.001" condim="4"/>
    </body>
  </worldbody>
  <equality>{h.equality}</equality>
  <actuator>{h.actuator}</actuator>
  <sensor>{h.sensor}</sensor>
</mujoco>"""


@dataclass
class ProbeRig:
    model: "mujoco.MjModel"
    data: "mujoco.MjData"
    hand_qadr: np.ndarray
    probe_qadr: int
    probe_body: int

    def reset(self, probe_pos=(0.0, 0.0, 0.0)) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.hand_qadr] = REST_JOINTS
        d.ctrl[:16] = REST_JOINTS
        d.qpos[self.probe_qadr : self.probe_qadr + 3] = probe_pos
        mujoco.mj_forward(m, d)

    def site(self, pad: str) -> int:
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "tactile_" + pad)
        assert sid >= 0
        return sid

    def press(
        self, pad: str, normal: float = 1.0, shear=(0.0, 0.0), offset=(0.0, 0.0), surface_shear_x: float = 0.0
    ) -> np.ndarray:
        """Press ``pad`` and return the settled tactile reading.

        Args:
            normal: force (N) pushing the probe into the pad.
            shear: force (N) on the probe along the pad's +x and +y (pad frame, see tavi.robot.tactile).
            offset: where to press, as a fraction of the pad's half length/width along pad x/y (flat pads), or as
                an angle (rad) around the tip's centre towards pad x/y (tip pads).
            surface_shear_x: force (N) along the local surface tangent at the pressed point that lies in the pad's
                x-z plane and points towards +x (equal to pad +x on flat pads and at a tip pad's centre).
        """
        self.reset()
        d = self.data
        sid = self.site(pad)
        R = d.site_xmat[sid].reshape(3, 3)
        centre = d.site_xpos[sid]
        out, pad_x, pad_y = -R[:, 2], R[:, 0], -R[:, 1]  # the documented pad frame, from the site frame
        spec = PADS[PAD_NAMES.index(pad)]
        if spec.kind == "flat":
            n = out
            surface = centre + PAD_SITE_DEPTH * n + offset[0] * spec.half_length * pad_x + offset[1] * spec.half_width * pad_y
        else:
            n = out + np.tan(offset[0]) * pad_x + np.tan(offset[1]) * pad_y
            n /= np.linalg.norm(n)
            surface = centre + TIP_RADIUS * n
        self.reset(probe_pos=surface + (PROBE_RADIUS + GAP) * n)
        assert self._probe_contacts() == [], "probe starts in contact"
        tangent_x = np.cross(pad_y, n)  # on the surface, in the pad's x-z plane, towards +x
        push_site = R.T @ (-normal * n)  # forces kept fixed relative to the pad while the finger yields
        shear_site = R.T @ (shear[0] * pad_x + shear[1] * pad_y + surface_shear_x * tangent_x)
        for k in range(int(round(SETTLE_S / TIMESTEP))):
            # Make contact first, then add the tangential force, so that the probe does not land off the spot.
            force_site = push_site + (shear_site if k * TIMESTEP >= SHEAR_AFTER_S else 0.0)
            d.xfrc_applied[self.probe_body, :3] = d.site_xmat[sid].reshape(3, 3) @ force_site
            mujoco.mj_step(self.model, d)
        link = f"{allegro.FINGER_PREFIX[spec.finger]}_{spec.link}"
        touched = self._probe_contacts()
        assert touched and set(touched) == {link}, f"probe touches {touched}, expected only {link}"
        assert np.abs(d.qvel[self.probe_qadr - 1 :]).max() < 1e-2, "probe did not settle"
        return read_tactile(self.model, d)

    def _probe_contacts(self) -> list[str]:
        m, d = self.model, self.data
        names = []
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if self.probe_body in (b1, b2):
                names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2 if b1 == self.probe_body else b1))
        return names


@pytest.fixture(scope="module")
def rig() -> ProbeRig:
    m = mujoco.MjModel.from_xml_string(_probe_scene_xml())
    d = mujoco.MjData(m)

    def qadr(name):
        return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])

    r = ProbeRig(
        model=m,
        data=d,
        hand_qadr=np.array([qadr(n) for n in allegro.JOINT_NAMES]),
        probe_qadr=qadr("probe_x"),
        probe_body=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "probe"),
    )
    assert r.probe_qadr == m.nq - 3  # the probe's dofs are the last three (used by the settle check)
    return r


def _pad_sum(reading: np.ndarray, pad: str) -> np.ndarray:
    return reading[PAD_NAMES.index(pad)].reshape(-1, 3).sum(axis=0)


def _weighted_taxel(reading: np.ndarray, pad: str) -> tuple[float, float]:
    w = reading[PAD_NAMES.index(pad), :, :, 2].astype(float)
    assert w.sum() > 0
    i, j = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
    return float((w * i).sum() / w.sum()), float((w * j).sum() / w.sum())


# ----------------------------------------------------------------------------------------------------------- tests
def test_rest_pose_is_free_of_contacts(rig):
    rig.reset(probe_pos=(0.0, 0.0, -1.0))
    assert rig.data.ncon == 0
    reading = read_tactile(rig.model, rig.data)
    assert reading.shape == TACTILE_SHAPE and reading.dtype == np.float32
    assert np.all(reading == 0)


@pytest.mark.parametrize("pad", PRESSED_PADS)
def test_pressed_pad_reads_the_normal_force_and_no_other_pad_does(rig, pad):
    reading = rig.press(pad, normal=1.0)
    k = PAD_NAMES.index(pad)
    total = _pad_sum(reading, pad)
    assert total[2] == pytest.approx(1.0, rel=0.1), f"{pad} normal sum {total}"
    assert np.all(reading[k, :, :, 2] >= -1e-6), "normal force must be positive when pressed"
    for other in range(NUM_PADS):
        if other != k:
            leak = float(np.abs(reading[other]).sum())
            assert leak < 0.02, f"pressing {pad} shows {leak:.3f} N on {PAD_NAMES[other]}"


@pytest.mark.parametrize("pad", ["index_proximal", "index_distal", "index_tip", "thumb_medial", "thumb_tip"])
@pytest.mark.parametrize("axis", [0, 1])
def test_shear_sign_follows_documented_pad_frame(rig, pad, axis):
    """The object pushes the pad along +x (or +y): 'x and y are the shear force the object exerts on the pad'."""
    shear = [0.0, 0.0]
    shear[axis] = 0.3
    total = _pad_sum(rig.press(pad, normal=1.0, shear=shear), pad)
    assert total[2] == pytest.approx(1.0, rel=0.1)
    assert total[axis] == pytest.approx(0.3, abs=0.05), f"{pad}: shear along pad axis {axis} reads {total}"
    assert abs(total[1 - axis]) < 0.05, f"{pad}: cross-axis shear {total}"


@pytest.mark.parametrize("pad", ["index_proximal", "index_medial", "index_tip", "thumb_distal", "thumb_tip"])
def test_taxel_index_follows_pad_axes(rig, pad):
    """i runs along the pad's x (palm side first), j along its y."""
    off = 0.5  # half way to the pad's edge (flat pads), 0.5 rad round the tip (tip pads)
    i_plus, _ = _weighted_taxel(rig.press(pad, offset=(off, 0.0)), pad)
    i_minus, _ = _weighted_taxel(rig.press(pad, offset=(-off, 0.0)), pad)
    _, j_plus = _weighted_taxel(rig.press(pad, offset=(0.0, off)), pad)
    _, j_minus = _weighted_taxel(rig.press(pad, offset=(0.0, -off)), pad)
    assert i_plus > i_minus + 0.5, f"{pad}: pressing towards +x gives mean i {i_plus:.2f}, towards -x {i_minus:.2f}"
    assert j_plus > j_minus + 0.5, f"{pad}: pressing towards +y gives mean j {j_plus:.2f}, towards -y {j_minus:.2f}"


def test_pad_x_points_towards_the_fingertip(rig):
    """The documented pad x is 'along the finger towards its tip': check it against the link geometry."""
    rig.reset(probe_pos=(0.0, 0.0, -1.0))
    d, m = rig.data, rig.model
    for spec in PADS:
        if spec.kind != "flat":
            continue
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{allegro.FINGER_PREFIX[spec.finger]}_{spec.link}")
        link_z = d.xmat[body].reshape(3, 3)[:, 2]
        link_x = d.xmat[body].reshape(3, 3)[:, 0]  # palmar side of the link
        R = d.site_xmat[rig.site(spec.name)].reshape(3, 3)
        np.testing.assert_allclose(R[:, 0], link_z, atol=1e-9, err_msg=spec.name)
        np.testing.assert_allclose(-R[:, 2], link_x, atol=1e-9, err_msg=spec.name)


def test_raw_to_pad_frame_layout():
    """touch_grid's [channel, row(site y), col(site x)] goes to [i(pad x), j(pad y = -site y), (x, y, z)]."""
    raw = np.zeros((NUM_PADS, 3, 4, 4))
    raw[2, 0, 1, 3] = 5.0  # pad 2, normal channel, row 1, column 3
    raw[2, 1, 1, 3] = 0.5  # shear along site x
    raw[2, 2, 1, 3] = 0.25  # shear along site y
    out = raw_to_pad_frame(raw.reshape(NUM_PADS, 48))
    assert out.shape == TACTILE_SHAPE and out.dtype == np.float32
    nz = np.argwhere(out != 0)
    assert {tuple(x[:3]) for x in nz} == {(2, 3, 2)}  # i = column 3, j = 3 - row 1 = 2
    np.testing.assert_allclose(out[2, 3, 2], [0.5, -0.25, 5.0])


@pytest.mark.xfail(
    strict=True,
    reason="documented limitation (tavi.robot.tactile): tip pads have a 70 degree window on a curved surface, so near the window's edge a "
    "contact force inside the friction cone can point away from the pad's central normal; the 'normal' channel "
    "(the projection on that one axis) then reads negative although the pad is pressed",
)
def test_tip_pad_normal_is_positive_when_pressed_near_window_edge(rig):
    pad = "index_tip"
    # 63 degrees round the tip, pushed 1 N into the surface and 0.8 N (inside the friction cone, mu = 1) along the
    # surface towards the pad's centre: a fingertip pressed sideways against an object's edge.
    reading = rig.press(pad, normal=1.0, offset=(1.1, 0.0), surface_shear_x=-0.8)
    total = _pad_sum(reading, pad)
    assert np.linalg.norm(total) == pytest.approx(np.hypot(1.0, 0.8), rel=0.1), "the contact is outside the window"
    assert total[2] > 0.0, total  # reads about -0.25 N
