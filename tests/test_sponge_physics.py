"""Sponge flipping's hidden physics (issue 13 §1): the squeeze decides the outcome, too light drops the sponge, too
hard crushes it (and it looks crushed), the privileged expert holds every sponge, and the tactile load law sets the
squeeze from what the pads feel during the test lift."""

from __future__ import annotations

import numpy as np
import pytest

from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, run_episode
from tavi.tasks import Condition, make_task
from tavi.tasks import sponge_flipping as sf
from tavi.tasks.touch import (ConstantResidualPolicy, PrivilegedExpertPolicy, TactileLoadSqueeze, fit_shear_load,
                              pad_shear)


@pytest.fixture(scope="module")
def env():
    e = TaviEnv("sponge_flipping", render_image=False, variation="physics")
    yield e
    e.close()


@pytest.fixture(scope="module")
def demo(env):
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    assert ep.success
    return np.asarray(ep.actions)


def _by_mass(env):
    return sorted(env.task.eval_conditions(), key=lambda c: c.physics.mass)


def test_sponge_has_hidden_physics_with_a_grip_window():
    cfg = make_task("sponge_flipping").config
    r = cfg.physics_range
    assert r is not None and r.break_factor > 1
    assert cfg.nominal_physics.mass == pytest.approx(r.mass[0]) and cfg.nominal_physics.friction == r.friction[1]
    # The squeeze joints are in the residual (the learner can squeeze), and the squeeze grows with m g / μ.
    assert any(sf.SQUEEZE_DIRECTION[d] for d in cfg.residual_dims if d < 16)
    light, heavy = r.make(r.mass[0], r.friction[1]), r.make(r.mass[1], r.friction[0])
    demo = make_task("sponge_flipping").demo_squeeze
    assert demo <= sf.squeeze_for(light) < demo + 0.02 and sf.squeeze_for(heavy) > demo + 0.15


def test_privileged_expert_holds_the_lightest_and_the_heaviest(env):
    conds = _by_mass(env)
    for c in (conds[0], conds[-1]):
        ep = run_episode(env, PrivilegedExpertPolicy(env), seed=1, condition=c)
        assert ep.success and not ep.broken, c


def test_the_demo_grip_drops_a_heavy_sponge_and_leaves_it_flat(env, demo):
    heavy = _by_mass(env)[-1]
    ep = run_episode(env, OpenLoopPolicy(demo), seed=0, condition=heavy)
    assert not ep.success and not ep.broken
    bid = env.task.object_body_id(env.model)
    thickness_axis_z = env.data.xmat[bid].reshape(3, 3)[2, 2]
    assert abs(thickness_axis_z) > 0.9, "a dropped sponge lies flat where the camera sees it"


def test_squeezing_a_light_sponge_hard_crushes_it_and_it_looks_crushed():
    env = TaviEnv("sponge_flipping", variation="physics", image_size=64)
    try:
        ep0 = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        light = _by_mass(env)[0]
        off = np.zeros(23)
        off[:16] = 0.1 * sf.SQUEEZE_DIRECTION
        ok = run_episode(env, OpenLoopPolicy(np.asarray(ep0.actions)), seed=0, condition=light, record=True)
        hard = run_episode(env, ConstantResidualPolicy(np.asarray(ep0.actions), off), seed=0, condition=light,
                           record=True)
        assert ok.success and not ok.broken
        assert hard.broken and not hard.success
        # The last frame shows it: the sponge's yellow is gone.
        def yellow(img):
            img = img.astype(int)
            return int(((img[..., 0] > 150) & (img[..., 1] > 120) & (img[..., 2] < 90)).sum())

        assert yellow(ok.observations[-1]["image"]) > 20
        assert yellow(hard.observations[-1]["image"]) == 0
    finally:
        env.close()


def test_grip_offsets_change_only_the_squeeze(env):
    task = env.task
    np.testing.assert_allclose(task.grip_offsets(task.demo_squeeze), 0.0, atol=1e-12)
    off = task.grip_offsets(task.demo_squeeze + 0.05)
    assert off.shape == (env.config.episode_length, 16)
    # Zero before the pinch, 0.05 rad on index j1-j3 while pinched, nothing on the other joints.
    assert np.abs(off[:20]).max() == 0
    np.testing.assert_allclose(off[45], 0.05 * sf.SQUEEZE_DIRECTION, atol=1e-12)
    assert np.abs(off[:, [0, *range(4, 16)]]).max() == 0


def test_tactile_load_law_reads_only_touch_and_squeezes_with_the_load(env, demo):
    fit, rel = fit_shear_load(env, n=8, seed=1000)
    assert rel < 0.3, f"the pads weigh badly: rms relative error {rel:.2f}"
    law = TactileLoadSqueeze(demo, env.task, fit, window=sf.TEST_WINDOW)
    # Only obs["tactile"] is read: an observation without the other keys works, and no touch means no squeeze.
    law.reset(None)
    none = np.zeros((15, 4, 4, 3), dtype=np.float32)
    for t in range(60):
        a = law.act({"tactile": none}, t)
        np.testing.assert_array_equal(a, demo[t])
    assert pad_shear(none) == 0.0
    light, heavy = _by_mass(env)[1], _by_mass(env)[-2]
    squeezes = []
    for c in (light, heavy):
        ep = run_episode(env, law, seed=0, condition=c)
        assert ep.success and not ep.broken, c
        squeezes.append(law.squeeze)
        assert law.mass_estimate == pytest.approx(c.physics.mass, rel=0.35)
    assert squeezes[1] > squeezes[0] + 0.05


def test_first_frame_is_identical_across_the_hidden_physics():
    env = TaviEnv("sponge_flipping", variation="physics", image_size=64)
    try:
        for c in _by_mass(env)[::3]:
            a = env.reset(seed=2, options={"condition": c})[0]["image"]
            b = env.reset(seed=2, options={"condition": Condition(c.placement, env.task.nominal_physics)})[0]["image"]
            np.testing.assert_array_equal(a, b)
    finally:
        env.close()
