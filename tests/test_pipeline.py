import json
from dataclasses import replace

import pytest

from tavi.learner.config import TrainConfig
from tavi.pipeline import RunConfig, quick_train_config, run_main


def _main(*argv):
    from tavi.cli import main

    return main(list(argv))


def test_bad_settings_fail_before_anything_is_made(tmp_path, capsys):
    out = tmp_path / "run"
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    for argv, msg in ((["--learner", "ppo"], "learner"),
                      (["--policy-inputs", "image", "smell"], "policy inputs"),
                      (["--arm-offset-window", "sometimes"], "arm-offset-window"),
                      (["--drqv2.nstep", "0"], "drqv2.nstep must be >= 1"),
                      (["--drqv2.no-such", "1"], "drqv2.no-such"),
                      (["--seed", "-1"], "seed must be >= 0"),
                      (["--quick", "--steps", "10"], "less than one sponge_flipping episode"),
                      (["--held-offset.ucb-beta", "2", "--learner", "drqv2"], "held_offset setting, but the learner "
                                                                              "is drqv2"),
                      (["--drqv2.nstep", "5"], "drqv2 setting, but the learner is held_touch"),
                      (["--residual-dims", "0", "4"], "no arm dims"),
                      (["--method", "avi", "--policy-inputs", "tactile"], "no tactile policy input"),
                      (["--image-encoder", str(tmp_path / "none.pt")], "encoder file not found"),
                      (["--image-encoder", str(garbage)], "not an encoder file")):
        rc = _main("run", "--out", str(out), *argv)
        err = capsys.readouterr().err
        assert rc == 2, argv
        assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err, err
        assert msg in err or msg.replace("-", "_") in err, (argv, err)
        assert not out.exists(), argv


def test_quick_sets_defaults_and_never_overrides_explicit_values():
    from tavi.learner.commands import tyro_parse as _tyro_parse

    quick = RunConfig(train=quick_train_config(), quick=True)
    cfg = _tyro_parse(RunConfig, ["--quick", "--drqv2.batch-size", "16", "--steps", "500"], "tavi run", quick)
    assert cfg.quick and cfg.train.steps == 500 and cfg.train.drqv2.batch_size == 16
    assert cfg.train.drqv2.seed_steps == 100  # the quick size where not given
    plain = _tyro_parse(RunConfig, [], "tavi run")
    assert plain.train == TrainConfig() and not plain.quick


@pytest.mark.slow
def test_quick_run_records_method_learner_variation_and_inputs(tmp_path):
    train = replace(quick_train_config(TrainConfig(task="sponge_flipping", learner="two_level",
                                                   policy_inputs=("image", "proprio", "start"))), steps=150)
    res = run_main(RunConfig(train=train, out=str(tmp_path / "run"), quick=True, progress=False))
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    train_cfg = json.loads((tmp_path / "run" / "train" / "config.json").read_text())
    for cfg in (saved["train_config"], train_cfg):
        assert cfg["policy_inputs"] == ["image", "proprio", "start"] and cfg["learner"] == "two_level"
        assert cfg["drqv2"]["seed_steps"] == 100  # the quick size
        assert cfg["image_encoder"] == "../encoders/image_tavi.pt"  # relative to the run directory
    for key, want in (("method", "tavi"), ("learner", "two_level"), ("variation", "full"),
                      ("policy_inputs", ["image", "proprio", "start"])):
        assert saved[key] == want and res[key] == want
    assert res["env_steps"] == 95 and 0 <= res["success_rate"] <= 1  # whole episodes within the 150-step budget
    assert saved["reward_ranking"]["episodes"] == 1  # the training history's reward ranking
    assert (tmp_path / "run" / "report.html").is_file()
    assert "Does the reward rank outcomes?" in (tmp_path / "run" / "report.html").read_text()
    _check_report_in_a_browser(tmp_path / "run" / "report.html")
    with pytest.raises(ValueError, match="exists and is not empty"):
        run_main(RunConfig(train=train, out=str(tmp_path / "run"), quick=True, progress=False))
    # the same demonstrations and encoder given (as a grid of tavi experiment shares them): nothing is retrained
    enc = tmp_path / "run" / "encoders" / "image_tavi.pt"
    given = replace(train, demo=str(tmp_path / "run" / "demos"), image_encoder=str(enc))
    again = run_main(RunConfig(train=given, out=str(tmp_path / "again"), quick=True, progress=False))
    assert again["encoder_given"] and again["encoder"] == str(enc.resolve()) and not res["encoder_given"]
    assert not (tmp_path / "again" / "encoders").exists() and not (tmp_path / "again" / "demos").exists()
    assert again["encoder_s"] < 1 and again["episodes"] == 10


def _check_report_in_a_browser(path):
    """The report as a person sees it: loads with no console error, every image and video resolves, not blank,
    with the map of conditions, the final frames and the settings as a table."""
    from browser_check import check_page, find_chromium, screenshot_is_blank

    text = path.read_text()
    for section in ("Which conditions failed", "Final frames", "Settings", "drqv2.nstep"):
        assert section in text
    if find_chromium() is None:
        return  # the page's own checks above still ran; the browser check is in test_report (skips with a reason)
    page = check_page(path)
    assert page.console_errors == [] and page.failed_requests == [] and page.broken_media == []
    assert len(page.images) >= 4 and page.videos and not screenshot_is_blank(page.screenshot)


def test_offline_methods_are_refused_by_tavi_train():
    from tavi.learner.trainer import check_settings

    with pytest.raises(ValueError, match="offline baseline"):
        check_settings(TrainConfig(task="peg_insertion", method="tdex"))
