"""``tavi encoder`` commands: errors, a quick tactile training, and the reward-quality report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from tavi.cli import main
from tavi.encoders.encoder import Encoder, load_encoder, save_encoder


def test_tactile_encoder_needs_byol(capsys):
    assert main(["encoder", "train", "--kind", "tactile", "--loss", "tavi", "--quick"]) == 2
    assert "BYOL" in capsys.readouterr().err


def test_missing_resnet_weights_is_a_clear_error(capsys, tmp_path):
    rc = main(["encoder", "eval", "--task", "peg_insertion", "--resnet-weights", str(tmp_path / "nope.pth")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.pth" in err and "not found" in err


def test_no_encoders_to_evaluate(capsys):
    assert main(["encoder", "eval", "--task", "peg_insertion", "--root", "empty"]) == 2
    assert "no encoders" in capsys.readouterr().err


def test_quick_tactile_training_saves_a_loadable_encoder(capsys):
    rc = main(["encoder", "train", "--task", "peg_insertion", "--kind", "tactile", "--loss", "byol", "--quick",
               "--tactile-repr", "stack", "--root", "enc", "--no-progress", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    enc = load_encoder(res["path"])
    assert enc.modality == "tactile" and enc.config["tactile_repr"] == "stack" and res["play_frames"] == 4 * 42
    assert enc.encode(np.zeros((3, 15, 4, 4, 3), np.float32)).shape == (3, enc.out_dim)
    assert any(p.name.startswith("events.out.tfevents") for p in Path(res["logdir"]).iterdir())  # TensorBoard
    assert main(["encoder", "eval", "--kind", "tactile", "--task", "peg_insertion", "--quick", "--root", "enc",
                 "--no-progress", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["encoder"] for r in rows] == ["tactile_byol_stack", "raw_720"]
    assert all(0 <= r["contact_set_acc"] <= 1 for r in rows)


def test_eval_prints_rows_and_draws_a_plot(capsys, tmp_path):
    torch.manual_seed(0)
    paths = []
    for loss in ("tavi", "bc"):
        enc = Encoder({"modality": "image", "backbone": "small_cnn", "loss": loss, "image_size": 84, "out_dim": 16})
        paths.append(str(save_encoder(enc, tmp_path / f"{loss}.pt")))
    rc = main(["encoder", "eval", "--task", "peg_insertion", "--quick", "--encoders", *paths, "--out", "rep",
               "--no-progress", "--json"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["encoder"] for r in rows] == ["tavi", "bc"]
    for r in rows:
        assert {"encoder", "spearman", "auroc", "spearman_final"} <= set(r) and r["rollouts"] == 8
        assert -1 <= r["spearman"] <= 1
    assert (tmp_path / "rep" / "report.png").stat().st_size > 1000
    assert len(list((tmp_path / "rep" / "features").glob("*.npy"))) == 2  # features cached per encoder


def test_demo_cache_name_changes_with_the_task_settings(tmp_path, monkeypatch):
    import dataclasses

    import tavi.tasks as tasks
    from tavi.encoders.cli import demo_cache_path

    a = demo_cache_path("peg_insertion", 19, 0, tmp_path)
    assert a == demo_cache_path("peg_insertion", 19, 0, tmp_path) and a.parent == tmp_path
    cls, cfg = tasks._REGISTRY["peg_insertion"]
    monkeypatch.setitem(tasks._REGISTRY, "peg_insertion", (cls, dataclasses.replace(cfg, episode_length=50)))
    assert demo_cache_path("peg_insertion", 19, 0, tmp_path) != a
