"""Encoders: losses, pairing, targets, BYOL EMA, save/load, errors, ResNet-18 loading, tactile layouts, metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from tavi.data.preprocess import AlignedDemo
from tavi.encoders.data import joint_change_target, split_by_demo, stack_demos, time_contrastive_pairs
from tavi.encoders.encoder import Encoder, EncoderFileError, load_encoder, pretrained_resnet18_encoder, save_encoder
from tavi.encoders.losses import BYOL, info_nce
from tavi.encoders.resnet import ResNet18, load_resnet18_weights
from tavi.encoders.reward_quality import auroc, cached_features, cosine_reward, spearman
from tavi.encoders.tactile import pad_stack, raw_vector, tactile_image, tactile_representation
from tavi.encoders.train import TrainConfig, _ImageObjective, train_image_encoder

torch.set_num_threads(1)


def _demo(T: int, size: int = 32, offset: float = 0.0, seed: int = 0) -> AlignedDemo:
    """A synthetic demo whose images brighten with time and whose state moves linearly."""
    rng = np.random.default_rng(seed)
    t = np.arange(T, dtype=np.float32)[:, None]
    base = rng.integers(0, 60, (size, size, 3))
    imgs = np.clip(base[None] + (t[:, :, None, None] * 12).astype(int), 0, 255).astype(np.uint8)
    return AlignedDemo.from_arrays(
        image=imgs, hand_joints=(0.05 * t + offset) * np.ones((T, 16), np.float32),
        arm_pose=np.concatenate([0.01 * t * np.ones((T, 3)), np.ones((T, 1)), np.zeros((T, 3))], 1).astype(np.float32),
        action=np.tile(np.linspace(0, 1, 23, dtype=np.float32), (T, 1)) * t / T)


# ---------------------------------------------------------------------------------------------------- losses
def test_info_nce_matches_hand_computed_value():
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k = torch.tensor([[2.0, 0.0], [1.0, 1.0]])  # norms must not matter
    tau = 0.5
    s = 1 / math.sqrt(2)
    # cosine logits / tau: row 0 = [1, s] / tau, row 1 = [0, s] / tau; positives on the diagonal
    l0 = -math.log(math.exp(1 / tau) / (math.exp(1 / tau) + math.exp(s / tau)))
    l1 = -math.log(math.exp(s / tau) / (math.exp(0.0) + math.exp(s / tau)))
    assert float(info_nce(q, k, tau)) == pytest.approx((l0 + l1) / 2, rel=1e-6)


def test_info_nce_leaves_same_phase_keys_out_of_the_negatives():
    torch.manual_seed(0)
    q, k = torch.randn(4, 8), torch.randn(4, 8)
    phase = torch.tensor([0.1, 0.12, 0.5, 0.9])
    masked = info_nce(q, k, 0.1, phase, phase_window=0.05)
    # by hand: anchors 0 and 1 do not see each other's key; 2 and 3 see every key
    logits = torch.nn.functional.normalize(q, dim=1) @ torch.nn.functional.normalize(k, dim=1).T / 0.1
    logits[0, 1] = logits[1, 0] = float("-inf")
    expect = torch.nn.functional.cross_entropy(logits, torch.arange(4))
    assert float(masked) == pytest.approx(float(expect), rel=1e-6)
    assert float(info_nce(q, k, 0.1, phase, phase_window=0.0)) == pytest.approx(float(info_nce(q, k, 0.1)))


def test_info_nce_rejects_bad_shapes_and_temperature():
    with pytest.raises(ValueError, match="query and keys"):
        info_nce(torch.zeros(3, 4), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="temperature"):
        info_nce(torch.ones(2, 4), torch.ones(2, 4), 0.0)


def test_positive_pairs_stay_inside_their_demo():
    pairs = time_contrastive_pairs([7, 4], k=5)
    assert pairs[:, 0].tolist() == [0, 1, 2, 3, 4, 5, 7, 8, 9]
    assert pairs[:, 1].tolist() == [5, 6, 6, 6, 6, 6, 10, 10, 10]  # clamped to each demo's last frame
    demo_of = np.repeat([0, 1], [7, 4])
    assert np.all(demo_of[pairs[:, 0]] == demo_of[pairs[:, 1]])
    # the boundary exactly at t + k must not be crossed either: demo 0 has 5 frames, anchor 0 + 5 = frame 5 = demo 1
    pairs = time_contrastive_pairs([5, 6], k=5)
    assert pairs[0].tolist() == [0, 4]
    with pytest.raises(ValueError):
        time_contrastive_pairs([5], k=0)


def test_joint_change_target_is_state_difference_hand_then_arm():
    d = _demo(9)
    s = d.state
    assert s.shape == (9, 23)
    np.testing.assert_allclose(s[:, :16], d.hand_joints)
    np.testing.assert_allclose(s[:, 16:], d.arm_pose)
    pairs = time_contrastive_pairs([9], k=5)
    tgt = joint_change_target(s, pairs)
    np.testing.assert_allclose(tgt[0], s[5] - s[0], atol=1e-7)
    np.testing.assert_allclose(tgt[6], s[8] - s[6], atol=1e-7)  # clamped positive
    # the training objective feeds exactly these targets, standardised with the training statistics
    cfg = TrainConfig(loss="tavi", image_size=32, batch_size=4)
    data = stack_demos([d])
    obj = _ImageObjective(cfg, data, torch.device("cpu"))
    sample = obj.sampler(data)
    x_t, x_tk, z, phase = sample(np.random.default_rng(0), 8)
    assert x_t.shape == (8, 3, 32, 32)
    assert torch.all((phase >= 0) & (phase < 1))  # anchors: every frame but the last
    back = z.numpy() * obj.t_std + obj.t_mean
    assert sorted(back[:, 0].round(5).tolist()) == sorted(tgt[:, 0].round(5).tolist())


def test_byol_target_follows_ema_rule():
    torch.manual_seed(0)
    byol = BYOL(nn.Sequential(nn.Linear(4, 8)), feat_dim=8, proj_dim=4, hidden=16, tau=0.9)
    old_t = [p.clone() for p in byol.target_encoder.parameters()]
    with torch.no_grad():
        for p in byol.online_encoder.parameters():
            p.add_(1.0)
    online = [p.clone() for p in byol.online_encoder.parameters()]
    byol.update_target()
    for t_new, t_old, o in zip(byol.target_encoder.parameters(), old_t, online):
        torch.testing.assert_close(t_new, 0.9 * t_old + 0.1 * o)
    # gradients reach only the online network
    byol.loss(torch.randn(6, 4), torch.randn(6, 4)).backward()
    assert all(p.grad is None for p in byol.target_encoder.parameters())
    assert any(p.grad is not None for p in byol.online_encoder.parameters())
    with pytest.raises(ValueError):
        BYOL(nn.Linear(4, 8), 8, tau=1.5)


# ---------------------------------------------------------------------------------------------------- data split
def test_split_is_by_demo_and_keeps_the_expert_demo():
    demos = [_demo(5, seed=i) for i in range(10)]
    train, val = split_by_demo(demos, 0.2, seed=3)
    assert len(train) == 8 and len(val) == 2
    assert demos[0] in train
    assert not any(v is t for v in val for t in train)


def test_demo_arrays_validate_shapes():
    d = _demo(4)
    with pytest.raises(ValueError, match="hand_joints"):
        AlignedDemo.from_arrays(d.image, d.hand_joints[:3], d.arm_pose, d.action)


# ---------------------------------------------------------------------------------------------------- training
@pytest.mark.parametrize("loss", ["tavi", "contrastive", "joint", "byol", "bc"])
def test_training_reduces_the_loss(loss):
    demos = [_demo(12, seed=i) for i in range(4)]
    cfg = TrainConfig(loss=loss, steps=25, batch_size=8, lr=1e-3, image_size=32, out_dim=16, val_every=10)
    enc, hist = train_image_encoder(demos[:3], cfg, demos[3:], task="toy", logdir="tb", progress=False)
    first = np.mean([h["loss"] for h in hist["train"][:1]])
    last = np.mean([h["loss"] for h in hist["train"][-1:]])
    assert np.isfinite(last) and last < first
    assert enc.config["loss"] == loss and enc.config["train"]["steps"] == 25 and hist["val"]
    assert enc.encode(demos[0].image).shape == (12, 16)


def test_training_is_reproducible_for_a_seed():
    """The same seed gives the same weights, whatever the torch RNG was before (the initial weights follow the seed
    too); another seed gives others."""
    demos = [_demo(12, seed=i) for i in range(3)]
    cfg = TrainConfig(loss="tavi", steps=5, batch_size=8, image_size=32, out_dim=16, seed=3)
    runs = []
    for noise in (0, 1):
        torch.manual_seed(100 + noise)  # a different global RNG state before each run
        enc, _ = train_image_encoder(demos, cfg, task="toy", logdir=None, progress=False)
        runs.append({k: v.clone() for k, v in enc.state_dict().items()})
    assert all(torch.equal(runs[0][k], runs[1][k]) for k in runs[0])
    other, _ = train_image_encoder(demos, TrainConfig(**{**cfg.__dict__, "seed": 4}), task="toy", logdir=None,
                                   progress=False)
    assert not all(torch.equal(runs[0][k], v) for k, v in other.state_dict().items())


# ---------------------------------------------------------------------------------------------------- save/load
def test_image_encoder_round_trip(tmp_path):
    enc = Encoder({"modality": "image", "backbone": "small_cnn", "loss": "tavi", "image_size": 32, "out_dim": 16})
    x = _demo(3).image
    path = save_encoder(enc, tmp_path / "e.pt")
    enc2 = load_encoder(path)
    np.testing.assert_allclose(enc2.encode(x), enc.encode(x), atol=1e-6)
    assert enc2.config["loss"] == "tavi" and enc2.input_shape == (32, 32, 3)
    assert enc2.encode(x[0]).shape == (1, 16)  # one observation


@pytest.mark.parametrize("kind", ["image", "stack", "raw"])
def test_tactile_encoder_round_trip(tmp_path, kind):
    from tavi.encoders.encoder import TACTILE_BACKBONES

    enc = Encoder({"modality": "tactile", "backbone": TACTILE_BACKBONES[kind], "loss": "byol", "tactile_repr": kind,
                   "tactile_scale": [0.2, 0.2, 0.5], "out_dim": 8})
    x = np.random.default_rng(0).normal(size=(5, 15, 4, 4, 3)).astype(np.float32)
    enc2 = load_encoder(save_encoder(enc, tmp_path / "t.pt"))
    np.testing.assert_allclose(enc2.encode(x), enc.encode(x), atol=1e-6)


def test_bad_encoder_files_give_clear_errors(tmp_path):
    with pytest.raises(EncoderFileError, match="does not exist"):
        load_encoder(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(EncoderFileError, match="junk.pt.*not a readable"):
        load_encoder(tmp_path / "junk.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(EncoderFileError, match="not a tavi encoder"):
        load_encoder(tmp_path / "other.pt")
    enc = Encoder({"modality": "image", "backbone": "small_cnn", "image_size": 32, "out_dim": 16})
    save_encoder(enc, tmp_path / "e.pt")
    payload = torch.load(tmp_path / "e.pt", weights_only=True)
    payload["config"]["out_dim"] = 32  # weights no longer fit
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(EncoderFileError, match="bad.pt.*do not fit"):
        load_encoder(tmp_path / "bad.pt")
    payload["version"] = 99
    torch.save(payload, tmp_path / "v.pt")
    with pytest.raises(EncoderFileError, match="version"):
        load_encoder(tmp_path / "v.pt")


def test_mismatched_input_shapes_are_rejected():
    enc = Encoder({"modality": "image", "backbone": "small_cnn", "image_size": 32, "out_dim": 16})
    with pytest.raises(ValueError, match=r"expects input of shape \(N, 32, 32, 3\)"):
        enc.encode(np.zeros((2, 84, 84, 3), np.uint8))
    tac = Encoder({"modality": "tactile", "backbone": "raw_mlp", "tactile_repr": "raw", "out_dim": 8})
    with pytest.raises(ValueError, match="15, 4, 4, 3"):
        tac.encode(np.zeros((2, 16, 4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="modality"):
        Encoder({"modality": "sound", "backbone": "raw_mlp"})


# ---------------------------------------------------------------------------------------------------- ResNet-18
#: A few keys of the standard ImageNet resnet18 state_dict (the layout every public checkpoint uses).
_TV_KEYS = ["conv1.weight", "bn1.running_mean", "bn1.num_batches_tracked", "layer1.0.conv1.weight",
            "layer1.1.bn2.bias", "layer2.0.downsample.0.weight", "layer2.0.downsample.1.running_var",
            "layer3.0.downsample.1.weight", "layer4.1.conv2.weight", "fc.weight", "fc.bias"]


def test_resnet18_keys_match_the_standard_layout_and_a_checkpoint_loads(tmp_path):
    sd = ResNet18().state_dict()
    assert len(sd) == 122 and all(k in sd for k in _TV_KEYS)
    assert tuple(sd["layer4.0.downsample.0.weight"].shape) == (512, 256, 1, 1) and tuple(sd["fc.weight"].shape) == (1000, 512)
    torch.manual_seed(1)
    ref = ResNet18()
    torch.save(ref.state_dict(), tmp_path / "resnet18.pth")
    net = load_resnet18_weights(tmp_path / "resnet18.pth")
    torch.testing.assert_close(net.state_dict()["layer3.1.conv1.weight"], ref.state_dict()["layer3.1.conv1.weight"])
    enc = pretrained_resnet18_encoder(tmp_path / "resnet18.pth")
    f = enc.encode(np.zeros((2, 84, 84, 3), np.uint8))
    assert f.shape == (2, 512) and np.all(np.isfinite(f))
    enc2 = load_encoder(save_encoder(enc, tmp_path / "pre.pt"))  # the artifact round-trips too
    np.testing.assert_allclose(enc2.encode(np.zeros((1, 84, 84, 3), np.uint8)), f[:1], atol=1e-5)


def test_resnet18_missing_or_wrong_weights(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pth.*supply"):
        load_resnet18_weights(tmp_path / "nope.pth")
    sd = ResNet18().state_dict()
    sd.pop("layer1.0.conv1.weight")
    torch.save(sd, tmp_path / "partial.pth")
    with pytest.raises(ValueError, match="missing keys"):
        load_resnet18_weights(tmp_path / "partial.pth")


# ---------------------------------------------------------------------------------------------------- tactile
def test_tactile_image_layout():
    x = np.zeros((15, 4, 4, 3), np.float32)
    for p in range(15):
        x[p] = p + 1  # every taxel of pad p reads p + 1
    x[0, 1, 2, 2] = 100.0  # thumb_medial, taxel (1, 2), z axis
    x[14, 3, 0, 0] = -7.0  # ring_tip, taxel (3, 0), x axis
    img = tactile_image(x)
    assert img.shape == (3, 16, 16)
    assert np.all(img[:, 0:4, 0:4] == 0)  # the padding cell: thumb has no proximal pad
    assert np.all(img[:, 0:4, 4:8] == 4)  # index_proximal (pad 3): row 0, column 1
    assert img[2, 4 + 1, 0 + 2] == 100.0  # thumb_medial: row 1, column 0
    assert img[0, 12 + 3, 12 + 0] == -7.0  # ring_tip: row 3, column 3
    assert np.all(img[:, 12:16, 8:12] == 11)  # middle_tip (pad 10)
    st = pad_stack(x)
    assert st.shape == (45, 4, 4) and st[0 * 3 + 2, 1, 2] == 100.0 and st[14 * 3 + 0, 3, 0] == -7.0
    assert raw_vector(x).shape == (720,)
    assert tactile_image(np.stack([x, x])).shape == (2, 3, 16, 16)  # batched
    with pytest.raises(ValueError, match="unknown tactile representation"):
        tactile_representation(x, "fft")


def test_play_data_collector_runs_and_touches():
    from tavi.encoders.tactile import collect_play_data

    play = collect_play_data("sponge_flipping", episodes=2, steps_per_episode=21, seed=0, progress=False)
    assert play.tactile.shape == (42, 15, 4, 4, 3) and play.episode.tolist() == [0] * 21 + [1] * 21
    assert play.contact_fraction > 0.1  # scripted grasps/presses on the object produce contact


# ---------------------------------------------------------------------------------------------------- metrics
def test_rank_metrics():
    assert spearman([1, 2, 3, 4], [10, 20, 25, 100]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))
    assert auroc([0.9, 0.8, 0.1, 0.2], [1, 1, 0, 0]) == 1.0
    assert auroc([0.1, 0.2, 0.9, 0.8], [1, 1, 0, 0]) == 0.0
    assert auroc([0.5, 0.5], [1, 0]) == 0.5
    assert auroc([0.3, 0.1, 0.2], [1, 0, 1]) == pytest.approx(1.0)
    assert math.isnan(auroc([0.1, 0.2], [1, 1]))
    np.testing.assert_allclose(cosine_reward(np.array([[1.0, 0], [0, 2.0], [-3.0, 0]]), np.array([2.0, 0])), [1, 0, -1])


def test_features_are_computed_once_and_cached(tmp_path):
    class Counting:
        calls = 0

        def encode(self, x):
            Counting.calls += 1
            return np.asarray(x, np.float32).reshape(len(x), -1)[:, :2]

    x = np.arange(12, dtype=np.float32).reshape(3, 4)
    a = cached_features(Counting(), "k1", x, tmp_path / "cache")
    b = cached_features(Counting(), "k1", x, tmp_path / "cache")
    np.testing.assert_array_equal(a, b)
    assert Counting.calls == 1
    cached_features(Counting(), "k1", x + 1, tmp_path / "cache")  # other data: recomputed
    assert Counting.calls == 2


def test_contact_probe_scores_informative_features_above_uninformative_ones():
    from tavi.encoders.tactile import PlayData, contact_probe

    rng = np.random.default_rng(0)
    n = 120
    tac = np.zeros((n, 15, 4, 4, 3), np.float32)
    pads = rng.integers(0, 3, n)  # each frame touches pad 0, 1 or 2
    tac[np.arange(n), pads, :, :, 2] = 1.0
    play = PlayData(tac, np.repeat(np.arange(10), 12))
    good = np.eye(3)[pads] + 0.01 * rng.normal(size=(n, 3))
    res = contact_probe(good, play)
    assert res["contact_set_acc"] == 1.0 and res["majority_set_acc"] == 0.0
    assert contact_probe(rng.normal(size=(n, 3)), play)["contact_set_acc"] < 0.8


def test_drop_still_frames_keeps_moving_frames_and_the_last():
    from tavi.encoders.data import drop_still_frames

    T = 12
    d = _demo(T)
    arm = d.arm_pose.copy()
    arm[:, :3] = 0.0
    arm[:, 0] = np.r_[np.arange(8) * 0.02, np.full(4, 7 * 0.02)]  # the palm moves 2 cm a step, then stands still
    hand = np.repeat(d.hand_joints[:1], T, axis=0)  # fingers never move
    still = drop_still_frames(AlignedDemo.from_arrays(d.image, hand, arm, d.action, d.tactile, d.success))
    assert len(still) == 9  # frames 0-7 moved 2 cm each; of the 4 still frames only the last is kept
    np.testing.assert_array_equal(still.image[-1], d.image[-1])
    np.testing.assert_array_equal(still.arm_pose[:8], arm[:8])
