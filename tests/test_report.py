"""The run report: every section present, settings as a table, and the page as a browser shows it."""

from __future__ import annotations

import numpy as np

from tavi.evaluation.report import flatten_settings, write_report


def _report(tmp_path, cost_shape=(10, 1), ranking=None):
    rng = np.random.default_rng(0)
    per_episode = {
        "tavi": [{"placement": [0.01 * i, -0.01 * i, 0.0], "success": i % 3 != 0} for i in range(10)],
        "open-loop base policy": [{"placement": [0.01 * i, -0.01 * i, 0.0], "success": i == 0} for i in range(10)],
    }
    results = {"task": "peg_insertion", "success_rate": 0.6, "seed": 3, "nominal": [0.0, 0.0, 0.0],
               "table": {"TAVI": {"successes": 6, "episodes": 10}, "open-loop base policy": {"successes": 1,
                                                                                             "episodes": 10}},
               "per_episode": per_episode,
               "train_config": {"task": "peg_insertion", "policy_inputs": ["image", "tactile"],
                                "agent": {"lr": 1e-4, "nstep": 3}, "residual_dims": None}}
    if ranking is not None:
        results["reward_ranking"] = ranking
    history = [{"episode": i, "reward": float(-i % 7), "success": i % 2 == 0} for i in range(30)]
    examples = {k: {"cost": rng.uniform(0, 1, cost_shape).tolist(), "episode": i, "reward": -1.0 - i}
                for i, k in enumerate(("success", "failure"))}
    frames = {k: [rng.integers(0, 255, (84, 84, 3), dtype=np.uint8) for _ in range(10)] for k in per_episode}
    return write_report(tmp_path, results, history, examples, final_frames=frames,
                        expert_final=rng.integers(0, 255, (84, 84, 3), dtype=np.uint8))


def test_settings_are_flattened_to_dotted_rows():
    rows = dict(flatten_settings({"a": 1, "agent": {"lr": 1e-4, "dims": [1, 2]}, "none": None}))
    assert rows == {"a": "1", "agent.lr": "0.0001", "agent.dims": "1, 2", "none": "—"}


def test_the_report_has_every_section_and_no_python_dict(tmp_path):
    page = _report(tmp_path).read_text()
    for section in ("Which conditions failed", "Final frames", "Training", "Reward of a successful", "Settings"):
        assert section in page
    assert "agent.lr" in page and "{'" not in page
    for png in ("conditions.png", "final_frames.png", "curves.png", "reward_examples.png"):
        assert (tmp_path / png).stat().st_size > 2000


def test_the_report_says_whether_the_reward_ranks_outcomes_and_flags_a_poor_ranking(tmp_path):
    from tavi.reward.ranking import reward_ranking

    history = [{"reward": r, "success": s, "broken": b} for r, s, b in
               ((-5.9, True, False), (-6.1, True, False), (-4.2, False, True), (-4.0, False, True), (-11, False, False))]
    ranking = reward_ranking(history)  # cracked episodes scored above the successes (the wide bowl, 2026-12-15)
    assert ranking["auroc_broken"] == 0.0 and ranking["auroc_other"] == 1.0
    (tmp_path / "poor").mkdir()
    (tmp_path / "good").mkdir()
    page = _report(tmp_path / "poor", ranking=ranking).read_text()
    assert "Does the reward rank outcomes?" in page and "ranks outcomes poorly" in page
    assert "against the episodes that broke the object" in page
    good = reward_ranking([dict(h, reward=-20.0) if h["broken"] else h for h in history])
    page = _report(tmp_path / "good", ranking=good).read_text()
    assert "Does the reward rank outcomes?" in page and "ranks outcomes poorly" not in page


def test_the_run_report_renders_in_a_real_browser(tmp_path):
    from browser_check import check_page, require_chromium, screenshot_is_blank

    require_chromium()
    for shape, sub in (((10, 1), "single"), ((12, 8), "full")):
        d = tmp_path / sub
        d.mkdir()
        page = check_page(_report(d, shape))
        assert page.console_errors == [] and page.failed_requests == [] and page.broken_media == []
        assert len(page.images) == 4 and not screenshot_is_blank(page.screenshot)
