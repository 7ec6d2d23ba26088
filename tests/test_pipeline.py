import json

import pytest

from tavi.pipeline import run_main


def test_bad_learner_settings_fail_before_anything_is_made(tmp_path):
    out = tmp_path / "run"
    for learner, msg in (({"no_such": 1}, "unknown learner settings"),
                         ({"agent": {"no_such": 1}}, "unknown agent or held_offset setting"),
                         ({"policy_inputs": ("image", "smell")}, "policy inputs"),
                         ({"agent": {"mc_target": True}}, "finite_horizon"),
                         ({"arm_offset_window": "sometimes"}, "arm_offset_window"),
                         ({"learner": "ppo"}, "learner must be"),
                         ({"learner": "held_offset", "policy_inputs": ("proprio",),
                           "held_offset": {"context": "features"}}, "image or start")):
        with pytest.raises(ValueError, match=msg):
            run_main(task="sponge_flipping", out=out, quick=True, progress=False, learner=learner)
    assert not out.exists()


def test_quick_run_takes_learner_settings(tmp_path):
    learner = {"arm_offset_window": "reach", "finite_horizon": True, "policy_inputs": ("image", "proprio", "start"),
               "agent": {"mc_target": True, "noise_hold": 5}}
    res = run_main(task="sponge_flipping", out=tmp_path / "run", quick=True, steps=150, progress=False,
                   learner=learner)
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    train = json.loads((tmp_path / "run" / "train" / "config.json").read_text())
    for cfg in (saved["train_config"], train):
        assert cfg["arm_offset_window"] == "reach" and cfg["finite_horizon"] is True
        assert cfg["policy_inputs"] == ["image", "proprio", "start"]
        assert cfg["agent"]["mc_target"] is True and cfg["agent"]["noise_hold"] == 5
        assert cfg["agent"]["seed_steps"] == 100  # the quick size stays where not overridden
    assert res["learner"] == "drqv2"
    assert res["env_steps"] == 95 and 0 <= res["success_rate"] <= 1  # whole episodes within the 150-step budget
    assert (tmp_path / "run" / "report.html").is_file()
