import numpy as np
import ot
import pytest

from tavi.reward import OTRewarder, RewardConfig, cosine_cost, ot_plan, ot_rewards


def test_cosine_cost_matches_definition():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(4, 6)), rng.normal(size=(3, 6))
    c = cosine_cost(x, y)
    i, j = 2, 1
    expect = 1 - x[i] @ y[j] / (np.linalg.norm(x[i]) * np.linalg.norm(y[j]))
    assert c.shape == (4, 3)
    assert c[i, j] == pytest.approx(expect, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plan_agrees_with_plain_sinkhorn(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(12, 8)), rng.normal(size=(9, 8))
    cost = cosine_cost(x, y)
    reg = 0.1
    plan = ot_plan(cost, reg)
    a, b = np.full(12, 1 / 12), np.full(9, 1 / 9)
    ref = ot.sinkhorn(a, b, cost, reg * cost.max(), numItermax=100000, stopThr=1e-14)
    np.testing.assert_allclose(plan, ref, atol=1e-6)
    np.testing.assert_allclose(plan.sum(1), a, atol=1e-9)
    np.testing.assert_allclose(plan.sum(0), b, atol=1e-9)


def test_ten_vs_one_closed_form_and_zero_elsewhere():
    rng = np.random.default_rng(3)
    ep, ex = rng.normal(size=(30, 5)), rng.normal(size=(20, 5))
    r, info = ot_rewards(ep, ex, RewardConfig(episode_frames=10, expert_frames=1), scale=2.0)
    goal = ex[-1]
    cos = ep @ goal / (np.linalg.norm(ep, axis=1) * np.linalg.norm(goal))
    expect = -2.0 * (1 - cos) / 10
    np.testing.assert_allclose(r[-10:], expect[-10:], atol=1e-12)
    assert np.all(r[:-10] == 0)
    assert list(info["expert_idx"]) == [19]


def test_all_frames_rewards_every_step():
    rng = np.random.default_rng(4)
    ep, ex = rng.normal(size=(15, 5)), rng.normal(size=(12, 5))
    r, info = ot_rewards(ep, ex, RewardConfig(episode_frames=None, expert_frames=None))
    assert info["plan"].shape == (15, 12)
    assert np.all(r < 0)


def test_identical_trajectory_gets_more_reward_than_a_different_one():
    rng = np.random.default_rng(5)
    ex = rng.normal(size=(20, 6))
    other = rng.normal(size=(20, 6))
    cfg = RewardConfig(episode_frames=None, expert_frames=None, reg=0.05)
    same, _ = ot_rewards(ex, ex, cfg)
    diff, _ = ot_rewards(other, ex, cfg)
    assert same.sum() > diff.sum()


def test_scale_set_after_first_episode_then_frozen():
    rng = np.random.default_rng(6)
    rewarder = OTRewarder(rng.normal(size=(20, 4)))
    r1, _ = rewarder(rng.normal(size=(30, 4)))
    assert r1.sum() == pytest.approx(-10.0)
    s = rewarder.scale
    r2, _ = rewarder(rng.normal(size=(30, 4)))
    assert rewarder.scale == s
    assert r2.sum() != pytest.approx(-10.0)


@pytest.mark.parametrize(
    "ep, ex, msg",
    [
        (np.zeros((5, 3)), np.zeros((4, 2)), "dim"),
        (np.zeros((0, 3)), np.zeros((4, 3)), "episode features"),
        (np.full((5, 3), np.nan), np.zeros((4, 3)), "NaN"),
        (np.zeros(5), np.zeros((4, 3)), "shape"),
    ],
)
def test_bad_features_give_clear_errors(ep, ex, msg):
    with pytest.raises(ValueError, match=msg):
        ot_rewards(ep, ex)


def test_bad_config():
    with pytest.raises(ValueError, match="episode_frames"):
        RewardConfig(episode_frames=0)
    with pytest.raises(ValueError, match="reg"):
        RewardConfig(reg=0)


def test_auroc_of_returns_ranks_success_against_each_failure_mode():
    from tavi.reward.ranking import auroc, reward_ranking

    assert auroc([2, 3], [0, 1]) == 1.0 and auroc([0], [1]) == 0.0 and auroc([1], [1]) == 0.5
    assert auroc([], [1]) is None
    hist = [{"reward": -1, "success": True, "broken": False}, {"reward": -2, "success": False, "broken": True},
            {"reward": -0.5, "success": False, "broken": False}]
    r = reward_ranking(hist)
    assert r["auroc_broken"] == 1.0 and r["auroc_other"] == 0.0 and r["auroc_all"] == 0.5 and r["broken"] == 1
