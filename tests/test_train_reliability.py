"""tavi train / tavi run as a user meets them: each bad input a one-line error naming the file or setting (exit 2),
nothing overwritten or half-written, Ctrl-C keeps the last checkpoint."""

import json

import pytest

from tavi.cli import main
from tavi.learner.trainer import CHECKPOINT, POLICY


def _train(out, enc, *extra):
    return main(["train", "--out", str(out), "--task", "peg_insertion", "--image-encoder", enc, "--steps", "95",
                 "--video-every", "0", "--no-progress", "--held-offset.seed-episodes", "1",
                 "--held-offset.candidates", "256", *extra])


def _one_line_error(capsys, rc, *needles):
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for n in needles:
        assert str(n) in err, (n, err)
    return err


@pytest.fixture
def run(image_encoder, tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(out, image_encoder) == 0
    capsys.readouterr()
    return out


def test_an_existing_run_is_not_replaced_without_overwrite(run, image_encoder, capsys):
    before = (run / CHECKPOINT).read_bytes()
    _one_line_error(capsys, _train(run, image_encoder), run, "--resume", "--overwrite")
    assert (run / CHECKPOINT).read_bytes() == before
    assert _train(run, image_encoder, "--overwrite", "--seed", "3") == 0
    assert json.loads((run / "config.json").read_text())["seed"] == 3
    capsys.readouterr()
    (run.parent / "other").mkdir()
    (run.parent / "other" / "notes.txt").write_text("mine")
    _one_line_error(capsys, _train(run.parent / "other", image_encoder, "--overwrite"), "not a training run")
    assert (run.parent / "other" / "notes.txt").read_text() == "mine"


def test_resume_extends_the_budget_or_says_why_not(run, capsys):
    assert main(["train", "--out", str(run), "--resume", "--steps", "190", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out)["env_steps"] == 190
    assert json.loads((run / "config.json").read_text())["steps"] == 190
    _one_line_error(capsys, main(["train", "--out", str(run), "--resume", "--steps", "95"]), "less than the 190")
    _one_line_error(capsys, main(["train", "--out", str(run), "--resume", "--seed", "4"]), "own settings", "seed")
    _one_line_error(capsys, main(["train", "--out", str(run.parent / "none"), "--resume"]), "config.json: missing")


@pytest.mark.parametrize("content", [b"", b"garbage, not a checkpoint", "truncate"])
def test_broken_checkpoints_give_one_line_errors(run, capsys, content):
    ck = run / CHECKPOINT
    ck.write_bytes(ck.read_bytes()[:200] if content == "truncate" else content)
    _one_line_error(capsys, main(["train", "--out", str(run), "--resume"]), ck)


@pytest.mark.parametrize("content", [None, "{not json", "[1, 2]", '{"task": "peg_insertion", "agent": {}}'])
def test_missing_or_malformed_config_json_gives_one_line_errors(run, capsys, content):
    cfg = run / "config.json"
    cfg.unlink() if content is None else cfg.write_text(content)
    _one_line_error(capsys, main(["train", "--out", str(run), "--resume"]), cfg)


def test_broken_policy_file_and_eval_of_a_run(run, capsys):
    assert main(["eval", "--task", "peg_insertion", "--policy", str(run), "--placements", "random", "--episodes",
                 "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 1
    (run / POLICY).write_bytes(b"\x00" * 10)
    from tavi.learner.policy import load_policy

    with pytest.raises(ValueError, match="policy.pt: not a readable policy file"):
        load_policy(run)


@pytest.mark.parametrize("argv, msg", [
    (["--steps", "-5"], "steps must be positive"),
    (["--seed", "-1"], "seed must be >= 0"),
    (["--video-every", "-1"], "video_every"),
    (["--drqv2.lr", "0", "--learner", "drqv2"], "drqv2.lr"),
    (["--held-offset.relative-box", "-1"], "relative_box"),
    (["--drqv2.nstep", "3"], None),  # a default value is harmless: not an error
    (["--drqv2.nstep", "4"], "drqv2 setting, but the learner is held_touch"),
    (["--steps", "10"], "less than one peg_insertion episode"),
])
def test_settings_are_checked_before_any_work(image_encoder, tmp_path, capsys, argv, msg):
    out = tmp_path / "run"
    rc = _train(out, image_encoder, *argv)
    if msg is None:
        assert rc == 0
        return
    _one_line_error(capsys, rc, msg)
    assert not out.exists()


def test_ctrl_c_keeps_the_last_checkpoint_without_a_traceback(image_encoder, tmp_path, capsys, monkeypatch):
    from tavi.learner.trainer import TaviTrainer

    calls = {"n": 0}
    real = TaviTrainer.run_episode

    def interrupted(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, *a, **kw)

    monkeypatch.setattr(TaviTrainer, "run_episode", interrupted)
    out = tmp_path / "run"
    assert _train(out, image_encoder, "--steps", "285") == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1
    monkeypatch.setattr(TaviTrainer, "run_episode", real)
    assert main(["train", "--out", str(out), "--resume", "--no-progress"]) == 0  # the checkpoint of episode 1
    assert json.loads(capsys.readouterr().out)["episodes"] == 3
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left behind
