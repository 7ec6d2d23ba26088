"""The touch-offset learner: one finger offset per episode, chosen from the pads at the demonstration's first touch
plus a delay, held while the demonstration holds the object."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi.learner.agent import EpisodeStart
from tavi.learner.touch_offset import TouchOffsetAgent, TouchOffsetConfig, hold_window

MASK = np.zeros(23)
MASK[[1, 5, 9, 13]] = 1.0
TOUCH = np.array([0.0] * 10 + [2.0] * 20 + [0.0] * 5)  # the demo touches from step 10 to 29
CFG = TouchOffsetConfig(seed_episodes=3, candidates=128, read_delay=3)


def _agent(tactile_slice=(10, 55)):
    return TouchOffsetAgent(60, 23, CFG, mask=MASK, seed=0, demo_touch=TOUCH, tactile_slice=tactile_slice)


def test_hold_window_spans_the_demonstrations_touch_from_the_read_step():
    read, w = hold_window(TOUCH, 0.5, 3)
    assert read == 13 and w[:13].sum() == 0 and w[13:30].all() and w[30:].sum() == 0
    with pytest.raises(ValueError, match="touch"):
        hold_window(np.zeros(10), 0.5, 3)


def test_hold_window_is_the_longest_touch_not_a_press_before_it():
    # a 4-step press (steps 5-8), no touch, then the hold (steps 14-33) and a brief touch at the release (38)
    touch = np.array([0.0] * 5 + [3.0] * 4 + [0.0] * 5 + [0.4] * 20 + [0.0] * 4 + [1.0] + [0.0] * 3)
    read, w = hold_window(touch, 0.2, 3)
    assert read == 17 and w[:17].sum() == 0 and w[17:34].all() and w[34:].sum() == 0
    read, _ = hold_window(touch, 0.5, 3)  # the hold's 0.4 N is below this threshold: only the press and release
    assert read == 8  # the press (longest of the two), its last step as the delay runs past it


def _episode(agent, vec_at_read, train=True):
    agent.episode_start(EpisodeStart({}, np.zeros(60)), train)
    out = []
    for t in range(len(TOUCH)):
        vec = vec_at_read if t == agent.read_step else np.full(60, 7.0)  # only the read step's pads count
        out.append(agent.act(vec, t, eval_mode=not train))
    return np.array(out)


def _touching(normal=2.0):
    vec = np.zeros(60)
    vec[12] = normal  # pad 0's normal force (N)
    return vec


def test_offset_is_zero_outside_the_window_held_inside_and_on_the_hand_dims_only():
    agent = _agent()
    acts = _episode(agent, _touching())
    assert np.all(acts[:agent.read_step] == 0) and np.all(acts[30:] == 0)
    held = acts[agent.read_step:30]
    assert np.abs(held).max() > 0 and np.all(held == held[0])
    assert np.all(held[:, MASK == 0] == 0)


def test_the_context_is_the_pads_at_the_read_step():
    agent = _agent()
    vec = np.zeros(60)
    vec[10:55] = np.tile([1.0, -2.0, 3.0], 15)
    np.testing.assert_allclose(agent.context(vec), [15.0, -30.0, 45.0])
    # without a tactile input the context is empty: one offset for all (the AVI ablation of this learner)
    assert _agent(tactile_slice=None).context(vec).tolist() == [0.0]


def test_the_context_reads_the_normalised_block_back_in_newtons():
    # a pad that hardly moved in the demonstration (std 0.5 N) and one that carried the load (std 4 N): the same
    # 2 N on each must count the same, not 8 times more on the quiet pad
    mean, std = np.zeros(45), np.full(45, 0.5)
    std[2::3][0], mean[2::3][0] = 4.0, 1.0  # pad 0's normal force
    agent = TouchOffsetAgent(60, 23, CFG, mask=MASK, seed=0, demo_touch=TOUCH, tactile_slice=(10, 55),
                             tactile_stats=(mean, std))
    raw = np.zeros(45)
    raw[2], raw[5] = 3.0, 2.0  # 3 N on pad 0, 2 N on pad 1
    vec = np.zeros(60)
    vec[10:55] = (raw - mean) / std
    np.testing.assert_allclose(agent.context(vec), [0.0, 0.0, 5.0])
    clone = TouchOffsetAgent.from_policy_state(agent.policy_state())
    np.testing.assert_allclose(clone.context(vec), [0.0, 0.0, 5.0])
    with pytest.raises(ValueError, match="tactile_stats"):
        TouchOffsetAgent(60, 23, CFG, mask=MASK, demo_touch=TOUCH, tactile_slice=(10, 55),
                         tactile_stats=(np.zeros(3), np.ones(3)))


@pytest.mark.slow
def test_the_bandit_learns_which_offset_pays_for_which_feel():
    """Payoff: the squeeze offset on dim 5 should equal the felt load (context); after enough episodes the
    greedy offset follows the load."""
    agent = TouchOffsetAgent(60, 23, TouchOffsetConfig(seed_episodes=10, candidates=1024), mask=MASK, seed=1,
                             demo_touch=TOUCH, tactile_slice=(10, 55))
    rng = np.random.default_rng(0)
    for _ in range(40):
        load = rng.uniform(-0.8, 0.8)
        vec = np.zeros(60)
        vec[12] = load * 15  # one pad's normal force (z) carries the load
        vec[15] = 15.0  # another pad presses steadily: the hand touches whatever the load
        acts = _episode(agent, vec)
        chosen = acts[agent.read_step, 5]
        agent.end_episode(np.array([-(chosen - load) ** 2]))
    for load in (-0.6, 0.0, 0.6):
        vec = np.zeros(60)
        vec[12] = load * 15
        vec[15] = 15.0
        got = _episode(agent, vec, train=False)[agent.read_step, 5]
        assert abs(got - load) < 0.3, (load, got)


def test_no_touch_at_the_read_step_keeps_the_demonstrations_grip_and_teaches_nothing():
    agent = _agent()
    acts = _episode(agent, _touching(0.1))  # 0.1 N: below the 0.2 N threshold, the grasp missed
    assert np.all(acts == 0)
    assert agent.end_episode(np.array([-1.0]))["finger_touched"] == 0.0 and len(agent.bandit.returns) == 0
    acts = _episode(agent, _touching(2.0))
    assert np.abs(acts).max() > 0
    assert agent.end_episode(np.array([-1.0]))["finger_touched"] == 1.0 and len(agent.bandit.returns) == 1
    # without a tactile input it cannot tell: it always acts (the AVI ablation)
    blind = _agent(tactile_slice=None)
    assert np.abs(_episode(blind, _touching(0.0))).max() > 0


def test_state_and_policy_round_trip():
    agent = _agent()
    for k in range(4):
        vec = np.zeros(60)
        vec[12] = k
        _episode(agent, vec)
        agent.end_episode(np.array([float(-k)]))
    clone = _agent()
    clone.load_state_dict(agent.state_dict())
    acting = TouchOffsetAgent.from_policy_state(agent.policy_state())
    vec = np.zeros(60)
    vec[12] = 1.5
    a = _episode(agent, vec, train=False)
    np.testing.assert_array_equal(a, _episode(clone, vec, train=False))
    np.testing.assert_array_equal(a, _episode(acting, vec, train=False))


def test_grip_space_moves_one_squeeze_along_the_direction():
    d = np.zeros(23)
    d[5], d[13] = 1.0, -1.0
    agent = TouchOffsetAgent(60, 23, CFG, mask=MASK, seed=0, demo_touch=TOUCH, tactile_slice=(10, 55), direction=d)
    assert agent.mask[[5, 13]].all() and agent.mask.sum() == 2
    acts = _episode(agent, _touching())
    held = acts[agent.read_step]
    assert held[5] == -held[13] and held[5] != 0 and np.all(held[[1, 9]] == 0)
    acting = TouchOffsetAgent.from_policy_state(agent.policy_state())
    agent.end_episode(np.array([-1.0]))
    np.testing.assert_array_equal(_episode(TouchOffsetAgent.from_policy_state(agent.policy_state()), np.ones(60),
                                           train=False), _episode(agent, np.ones(60), train=False))
    with pytest.raises(ValueError, match="direction"):
        bad = np.zeros(23)
        bad[2] = 1.0  # off the mask
        TouchOffsetAgent(60, 23, CFG, mask=MASK, demo_touch=TOUCH, direction=bad)
    del acting


def test_extrapolate_is_on_by_default_and_a_policy_saved_before_it_keeps_acting_without_it():
    agent = _agent()
    assert TouchOffsetConfig().extrapolate and agent.bandit.config.extrapolate
    _episode(agent, _touching())
    agent.end_episode(np.array([-1.0]))
    old = agent.policy_state()
    del old["config"]["extrapolate"]
    del old["bandit"]["config"]["extrapolate"]
    clone = TouchOffsetAgent.from_policy_state(old)
    assert not clone.config.extrapolate and not clone.bandit.config.extrapolate


def test_extrapolate_changes_nothing_without_touch():
    """The AVI ablation (no tactile input) has one context for every episode: with or without ``extrapolate`` it
    chooses the same offsets."""
    chosen = {}
    for ext in (False, True):
        cfg = TouchOffsetConfig(seed_episodes=3, candidates=128, read_delay=3, extrapolate=ext)
        agent = TouchOffsetAgent(60, 23, cfg, mask=MASK, seed=0, demo_touch=TOUCH, tactile_slice=None)
        out = []
        for i in range(6):
            acts = _episode(agent, _touching())
            out.append(acts[agent.read_step].copy())
            agent.end_episode(np.array([-float(np.abs(acts[agent.read_step, 5] - 0.2))]))
        out.append(_episode(agent, _touching(), train=False)[agent.read_step])
        chosen[ext] = np.array(out)
    np.testing.assert_array_equal(chosen[False], chosen[True])


def _saved_episode(path, mass, friction, rng, informative_step=5, steps=10):
    from tavi.data import save_demo
    from tavi.data.demo import Demo, Stream

    tac = rng.normal(0.0, 0.01, (steps + 1, 15, 4, 4, 3))  # per-axis sums: about 0.15 N of noise
    tac[informative_step, 6, 0, 0, 0] += np.log(mass * 9.81 / friction)  # the load shows as shear at one step
    ts = np.arange(steps + 1) / 10.0
    streams = {"tactile": Stream(tac, ts, "N", "", 10.0),
               "image": Stream(np.zeros((steps + 1, 8, 8, 3), np.uint8), ts, "rgb", "", 10.0),
               "hand_joints": Stream(np.zeros((steps + 1, 16)), ts, "rad", "", 10.0),
               "arm_pose": Stream(np.tile([0, 0, 0, 1.0, 0, 0, 0], (steps + 1, 1)), ts, "m, wxyz", "", 10.0)}
    demo = Demo(task="sponge_flipping", streams=streams,
                actions=np.zeros((steps, 23)), action_timestamps=ts[:-1],
                metadata={"physics": {"mass": mass, "friction": friction}})
    save_demo(demo, path)


def test_touch_context_finds_the_step_where_the_pads_tell_the_load(tmp_path, capsys):
    from tavi.bench.touch_context import main as bench_main
    from tavi.bench.touch_context import touch_context

    rng = np.random.default_rng(0)
    ep = tmp_path / "run" / "train" / "episodes"
    ep.mkdir(parents=True)
    for i in range(40):
        _saved_episode(ep / f"episode_{i:03d}.h5", rng.uniform(0.03, 0.8), rng.uniform(0.7, 1.0), rng)
    out = touch_context([tmp_path / "run"])
    r2 = {r["step"]: r["r2"] for r in out["rows"]}
    assert out["episodes"] == 40 and len(r2) == 10
    assert r2[5] > 0.8
    assert max(v for k, v in r2.items() if k != 5) < 0.3
    assert bench_main([str(tmp_path / "run"), "--steps", "4:6", "--json"]) == 0
    assert [r["step"] for r in json.loads(capsys.readouterr().out)["rows"]] == [4, 5]
    # bad input: a range outside the episodes, a directory without episodes, an episode without its physics
    assert bench_main([str(tmp_path / "run"), "--steps", "4:60"]) == 2
    assert "--steps" in capsys.readouterr().err
    assert bench_main([str(tmp_path)]) == 2
    assert "no training episodes" in capsys.readouterr().err
    bad = tmp_path / "bad" / "train" / "episodes"
    bad.mkdir(parents=True)
    for i in range(12):
        _saved_episode(bad / f"e{i}.h5", 0.1, 0.8, rng)
    from tavi.data import load_demo, save_demo
    d = load_demo(bad / "e0.h5")
    d.metadata = {}
    (bad / "e0.h5").unlink()
    save_demo(d, bad / "e0.h5")
    assert bench_main([str(tmp_path / "bad")]) == 2
    assert "metadata.physics" in capsys.readouterr().err
