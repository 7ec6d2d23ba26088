"""The offline baselines on tiny synthetic data (no simulation, except the one slow end-to-end run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tavi.baselines import load_policy
from tavi.baselines.bet import BeTConfig, BeTPolicy, fit_bet, fit_bet_arrays, focal_loss, window_indices
from tavi.baselines.features import ObservationFeatures, pad_force_sums
from tavi.baselines.tdex import TDexConfig, TDexPolicy, fit_tdex, normalised_distances
from tavi.data.preprocess import AlignedDemo
from tavi.io import InputError


def _proprio_policy(points: np.ndarray, k: int) -> TDexPolicy:
    """T-Dex over ``proprio`` features only; action i = [i, 0, …] so the chosen frame can be read off."""
    feats = ObservationFeatures(None, None, ("proprio",))
    actions = np.zeros((len(points), 23))
    actions[:, 0] = np.arange(len(points))
    return TDexPolicy(feats, {"proprio": points}, actions, TDexConfig(k=k, modalities=("proprio",)))


# ----------------------------------------------------------------------------------------------- T-Dex
def test_tdex_executes_the_nearest_frames_action():
    pts = np.arange(10, dtype=np.float32)[:, None] * np.ones((1, 23), np.float32)  # frame i at i·(1, …, 1)
    pol = _proprio_policy(pts, k=0)
    for i in (0, 3, 9):
        q = {"proprio": pts[i] + 0.2}
        assert pol.act_features(q)[0] == i
        assert pol.act_features(q)[0] == i  # k = 0: no exclusion, the same neighbour again


def test_tdex_excludes_the_last_k_choices():
    # frames on a line; the query sits at 0, so the distance ranking is 0, 1, 2, 3, ...
    pts = np.arange(12, dtype=np.float32)[:, None] * np.ones((1, 23), np.float32)
    q = {"proprio": pts[0] - 0.1}
    pol = _proprio_policy(pts, k=3)
    chosen = [int(pol.act_features(q)[0]) for _ in range(8)]
    # the buffer holds the last 3 choices: 0, 1, 2, 3, then 0 is free again (it left the buffer), then 1, ...
    assert chosen == [0, 1, 2, 3, 0, 1, 2, 3]
    pol.reset(None)
    assert int(pol.act_features(q)[0]) == 0  # a new episode starts with an empty buffer
    # T-Dex's k = 20: a query repeated 21 times walks through the 21 nearest frames before reusing the first
    pts = np.arange(30, dtype=np.float32)[:, None] * np.ones((1, 23), np.float32)
    pol = _proprio_policy(pts, k=20)
    assert [int(pol.act_features(q)[0]) for _ in range(22)] == list(range(21)) + [0]


def test_tdex_distances_are_min_max_normalised_per_modality_and_weighted():
    rng = np.random.default_rng(0)
    db = {"a": rng.normal(size=(50, 4)), "b": 1000.0 * rng.normal(size=(50, 6))}
    q = {"a": db["a"][7], "b": db["b"][20]}
    d = normalised_distances(q, db, {"a": 1.0, "b": 1.0})
    assert d.shape == (50,) and d.min() >= 0 and d.max() <= 2
    # without the normalisation the 1000× larger block would decide alone; with it, a weight decides
    assert int(np.argmin(normalised_distances(q, db, {"a": 1.0, "b": 0.0}))) == 7
    assert int(np.argmin(normalised_distances(q, db, {"a": 0.0, "b": 1.0}))) == 20
    da = np.linalg.norm(db["a"] - q["a"], axis=1)
    np.testing.assert_allclose(normalised_distances(q, db, {"a": 2.0}), 2 * (da - da.min()) / (da.max() - da.min()))


class _MeanColour:
    """A stand-in image encoder: the mean colour of each image (3-d)."""

    def encode(self, x, batch_size=256):
        return np.asarray(x, np.float32).mean(axis=(1, 2))


def _demo(T: int, colour: float, action0: float, size: int = 16, seed: int = 0) -> AlignedDemo:
    rng = np.random.default_rng(seed)
    actions = np.zeros((T, 23), np.float32)
    actions[:, 0] = action0 + np.arange(T)
    actions[:, 16:] = [0.06, 0.0, 0.3, 1, 0, 0, 0]  # a valid palm target (the env refuses a zero quaternion)
    img = np.full((T, size, size, 3), colour, np.uint8)
    img[:, 0, 0, 0] = np.arange(T) * 3  # frames within a demo differ a little
    return AlignedDemo.from_arrays(img, rng.normal(0, 0.01, (T, 16)).astype(np.float32),
                                   np.tile(np.array([0, 0, 0.3, 1, 0, 0, 0], np.float32), (T, 1)), actions,
                                   np.zeros((T, 15, 4, 4, 3), np.float32))


def test_fit_tdex_uses_the_demo_frame_actions():
    demos = [_demo(6, 40, 0.0), _demo(6, 200, 100.0)]
    pol = fit_tdex(demos, _MeanColour(), None, TDexConfig(k=20, modalities=("image",)))
    assert len(pol) == 12
    obs = {"image": demos[1].image[2], "tactile": demos[1].tactile[2], "hand_joints": demos[1].hand_joints[2],
           "arm_pose": demos[1].arm_pose[2]}
    a = pol.act(obs, 0)
    assert a.shape == (23,) and a[0] == 102.0  # the action sent after the nearest frame (demo 1, frame 2)
    assert pol.act(obs, 1)[0] != 102.0  # that frame is now excluded


def test_tdex_save_load_round_trip(tmp_path, image_encoder):
    from tavi.encoders.encoder import load_encoder

    enc = load_encoder(image_encoder, device="cpu")
    rng = np.random.default_rng(1)
    demos = []
    for i in range(2):
        d = _demo(5, 50 + 80 * i, 10.0 * i, size=84)
        d.image[:] = rng.integers(0, 255, d.image.shape, dtype=np.uint8)
        d.tactile[:] = rng.normal(size=d.tactile.shape)
        demos.append(d)
    pol = fit_tdex(demos, enc, None, TDexConfig(k=2, weights={"image": 1.0, "tactile": 0.5}))
    pol.save(tmp_path / "tdex")
    with pytest.raises(InputError, match="not empty"):
        pol.save(tmp_path / "tdex")
    back = load_policy(tmp_path / "tdex")
    assert isinstance(back, TDexPolicy) and back.config == pol.config
    obs = {"image": demos[1].image[3], "tactile": demos[1].tactile[3]}
    for step in range(4):
        np.testing.assert_array_equal(back.act(obs, step), pol.act(obs, step))


def test_tdex_bad_input():
    with pytest.raises(InputError, match="k"):
        TDexConfig(k=-1)
    with pytest.raises(InputError, match="not in use"):
        TDexConfig(modalities=("image",), weights={"tactile": 1.0})
    with pytest.raises(InputError, match="modalities"):
        TDexConfig(modalities=("smell",))
    with pytest.raises(InputError, match="no image encoder"):
        fit_tdex([_demo(4, 10, 0)], None, None)
    with pytest.raises(InputError, match="at least one"):
        fit_tdex([], _MeanColour(), None)


def test_load_policy_refuses_other_directories(tmp_path):
    with pytest.raises(InputError, match="not a baseline policy"):
        load_policy(tmp_path)
    (tmp_path / "tdex.json").write_text("{not json")
    with pytest.raises(InputError, match="JSON"):
        TDexPolicy.load(tmp_path)
    (tmp_path / "bet.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputError, match="format"):
        BeTPolicy.load(tmp_path)


def test_pad_force_sums():
    t = np.zeros((2, 15, 4, 4, 3), np.float32)
    t[1, 4, :, :, 2] = 0.5
    f = pad_force_sums(t)
    assert f.shape == (2, 45) and f[1, 4 * 3 + 2] == pytest.approx(8.0) and f.sum() == pytest.approx(8.0)
    with pytest.raises(ValueError, match="15, 4, 4, 3"):
        pad_force_sums(np.zeros((2, 15, 16, 3)))


# ----------------------------------------------------------------------------------------------- BeT
def _bimodal_data(n: int = 400, seed: int = 0):
    """Context c = 0: the action is (+1, +1) or (−1, −1) with equal odds; c = 1: always (0.5, 0.5)."""
    rng = np.random.default_rng(seed)
    c = rng.integers(0, 2, n)
    obs = np.stack([c, rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)], 1).astype(np.float32)
    mode = np.where(c == 0, rng.choice([-1.0, 1.0], n), 0.5)
    return obs, (mode[:, None] + rng.normal(0, 0.02, (n, 2))).astype(np.float32)


def _near(samples, value, tol=0.2):
    return float(np.mean(np.all(np.abs(samples - value) < tol, axis=1)))


SMALL = dict(n_bins=8, n_layer=2, n_head=2, n_embd=32, window=1, steps=400, dropout=0.0)


def test_bet_reproduces_a_bimodal_action_distribution_that_mse_averages_away():
    obs, act = _bimodal_data()
    pol, hist = fit_bet_arrays(obs, act, [len(obs)], BeTConfig(**SMALL))
    assert hist["loss"][-1] < hist["loss"][0]
    # one draw per training observation of context 0: about half near each mode, none in between
    x0 = pol.standardise(obs[obs[:, 0] == 0])
    s = np.concatenate([pol.sample(x, 1) for x in x0[:, None]])
    up, down = _near(s, 1.0), _near(s, -1.0)
    assert up > 0.25 and down > 0.25 and up + down > 0.9, (up, down)
    s1 = pol.sample(pol.standardise(np.array([[1.0, 0.0, 0.0]])), 500)
    assert _near(s1, 0.5) > 0.85  # the distribution follows the observation

    # a plain MSE regressor on the same data predicts about the mean of the two modes for context 0
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 64), torch.nn.ReLU(), torch.nn.Linear(64, 2))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    xo, ya = torch.from_numpy(obs), torch.from_numpy(act)
    for _ in range(500):
        opt.zero_grad()
        torch.nn.functional.mse_loss(net(xo), ya).backward()
        opt.step()
    pred = net(xo[obs[:, 0] == 0]).detach().numpy()
    assert _near(pred, 1.0) + _near(pred, -1.0) < 0.1 and abs(float(pred.mean())) < 0.3, pred


def test_bet_window_and_sampling_are_reproducible():
    assert window_indices([3, 2], 3).tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4]]
    obs, act = _bimodal_data(200)
    cfg = BeTConfig(**{**SMALL, "window": 3, "steps": 30})
    p1, _ = fit_bet_arrays(obs, act, [100, 100], cfg)
    p2, _ = fit_bet_arrays(obs, act, [100, 100], cfg)
    x = p1.standardise(obs[:5])
    a1 = [p1.act_vector(v) for v in x]
    a2 = [p2.act_vector(v) for v in x]
    np.testing.assert_array_equal(np.array(a1), np.array(a2))
    assert len(p1._window) == 3


def test_focal_loss():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.0, 3.0, 0.0]])
    y = torch.tensor([0, 1])
    assert float(focal_loss(logits, y, 0.0)) == pytest.approx(float(torch.nn.functional.cross_entropy(logits, y)))
    assert float(focal_loss(logits, y, 2.0)) < float(focal_loss(logits, y, 0.0))


def test_bet_defaults_are_the_papers():
    c = BeTConfig()
    assert (c.n_bins, c.n_layer, c.n_head, c.n_embd) == (64, 6, 6, 120)


def test_fit_bet_on_demos_save_load(tmp_path, image_encoder):
    from tavi.encoders.encoder import load_encoder

    enc = load_encoder(image_encoder, device="cpu")
    rng = np.random.default_rng(2)
    demos = [_demo(12, 60, 0.0, size=84, seed=1), _demo(12, 160, 5.0, size=84, seed=2)]
    for d in demos:
        d.image[:] = rng.integers(0, 255, d.image.shape, dtype=np.uint8)
    pol, _ = fit_bet(demos, enc, None, BeTConfig(**{**SMALL, "window": 3, "steps": 20}), device="cpu")
    obs = {"image": demos[0].image[0], "tactile": demos[0].tactile[0], "hand_joints": demos[0].hand_joints[0],
           "arm_pose": demos[0].arm_pose[0]}
    pol.save(tmp_path / "bet")
    back = load_policy(tmp_path / "bet")
    assert isinstance(back, BeTPolicy)
    np.testing.assert_array_equal(pol.act(obs, 0), back.act(obs, 0))
    assert pol.act(obs, 1).shape == (23,)
    with pytest.raises(InputError, match="n_bins"):
        fit_bet(demos[:1], enc, None, BeTConfig(**{**SMALL, "n_bins": 64}))
    with pytest.raises(InputError, match="divisible"):
        BeTConfig(n_embd=100, n_head=6)


# ----------------------------------------------------------------------------------------------- run
def test_run_baseline_bad_input(tmp_path):
    from tavi.baselines.run import run_baseline

    with pytest.raises(InputError, match="unknown baseline method"):
        run_baseline("knn", "peg_insertion", tmp_path / "a")
    with pytest.raises(InputError, match="unknown task"):
        run_baseline("tdex", "juggling", tmp_path / "a")
    with pytest.raises(InputError, match="variation must be one of"):
        run_baseline("tdex", "peg_insertion", tmp_path / "a", variation="paper")
    with pytest.raises(InputError, match="unknown tdex settings"):
        run_baseline("tdex", "peg_insertion", tmp_path / "a", settings={"steps": 3})
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / "results.json").write_text("{}")
    with pytest.raises(InputError, match="finished"):
        run_baseline("bet", "peg_insertion", tmp_path / "done")
    with pytest.raises(InputError, match="AlignedDemo"):
        run_baseline("bet", "peg_insertion", tmp_path / "b", demos=[np.zeros(3)])
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["tdex", "bet"])
def test_run_baseline_quick_end_to_end(tmp_path, method):
    from tavi.baselines.run import run_baseline

    res = run_baseline(method, "peg_insertion", tmp_path / "run", quick=True, progress=False)
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved == res
    assert res["episodes"] == 10 and len(res["per_episode"]) == 10
    assert res["successes"] == sum(e["success"] for e in res["per_episode"])
    assert res["success_rate"] == res["successes"] / 10
    assert {"task", "method", "seed", "wall_s"} <= set(res) and res["method"] == method
    assert load_policy(tmp_path / "run" / "policy").name == method


@pytest.mark.slow
def test_run_baseline_with_given_demos_trains_the_encoder_on_them(tmp_path):
    from tavi.baselines.run import run_baseline

    rng = np.random.default_rng(3)
    demos = [_demo(12, 40 + 60 * i, float(i), size=84, seed=i) for i in range(3)]
    for d in demos:
        d.image[:] = rng.integers(0, 255, d.image.shape, dtype=np.uint8)
    res = run_baseline("tdex", "sponge_flipping", tmp_path / "run", quick=True, demos=demos, progress=False,
                       variation="physics")
    assert res["demos"] == 3 and res["demo_frames"] == 36 and res["episodes"] == 10
    from tavi.tasks import make_task

    # evaluated at the physics regime's conditions (placements a few millimetres from the nominal), not the full's
    assert res["variation"] == "physics"
    want = [c.placement.as_array()[:2] for c in make_task("sponge_flipping", variation="physics").eval_conditions()]
    assert np.allclose([e["placement"][:2] for e in res["per_episode"]], want)
    assert not (tmp_path / "run" / "encoders" / "sponge_flipping" / "cache").exists()  # no task demos were made
    from tavi.encoders.encoder import load_encoder

    assert load_encoder(tmp_path / "run" / "encoders" / "image_tavi.pt").config["train_frames"] > 0
