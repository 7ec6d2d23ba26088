"""Experiment grids: specs, skipping finished runs, resuming after a failure or a kill, Ray, the outputs."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tavi.experiments import PAPER, grid, run_experiment
from tavi.experiments.specs import TABLE1_METHODS
from tavi.tasks import TASK_NAMES


def fake_runner(spec, run_dir: Path, quick: bool) -> dict:
    """Writes a results.json whose success rate depends on the method and seed (no simulation)."""
    rate = {"tavi": 0.8, "avi": 0.5}.get(spec.method, 0.1) + 0.1 * (spec.seed % 2)
    res = {"task": spec.task, "method": spec.method, "seed": spec.seed, "success_rate": rate,
           "successes": round(10 * rate), "episodes": 10, "wall_s": 0.0, "quick": quick}
    if spec.method not in ("tdex", "bet"):  # the online methods' training history's reward ranking
        res["reward_ranking"] = {"auroc_all": 0.9, "auroc_broken": 0.25 if spec.method == "avi" else 1.0}
    (run_dir / "results.json").write_text(json.dumps(res))
    (run_dir / "report.html").write_text("<html></html>")
    return res


def niceness_runner(spec, run_dir: Path, quick: bool) -> dict:
    """:func:`fake_runner`, recording the worker process's niceness in its results.json."""
    res = {**fake_runner(spec, run_dir, quick), "nice": os.nice(0)}
    (run_dir / "results.json").write_text(json.dumps(res))
    return res


def fake_preparer(key, shared_dir: Path, quick: bool) -> dict:
    """Writes a stand-in encoder file (no simulation)."""
    (shared_dir / "enc.pt").write_text(f"{key.task} {key.seed}")
    return {"demo": str(shared_dir / "demos"), "image_encoder": str(shared_dir / "enc.pt")}


def test_table1_grid_covers_the_existing_tasks_and_names_the_missing_ones():
    specs, notes = grid("table1", seeds=2)
    assert {s.task for s in specs} == set(TASK_NAMES)
    assert len(specs) == len(TASK_NAMES) * len(TABLE1_METHODS) * 2
    assert len({s.run_id for s in specs}) == len(specs)
    missing = set(PAPER["table1"]["tavi"]) - set(TASK_NAMES)
    notes = [n for n in notes if "not in this simulation" in n]
    assert len(notes) == len(missing) and all(any(t in n for n in notes) for t in missing)


def test_table1_runs_the_touch_learner_in_the_physics_regime_on_the_seeds_asked_for():
    specs, notes = grid("table1", tasks=("sponge_flipping",), seeds=2, first_seed=8)
    assert sorted({s.seed for s in specs}) == [8, 9]
    assert {s.run_id.split("/")[-1] for s in specs} == {"seed_8", "seed_9"}
    online = [s for s in specs if s.method not in ("tdex", "bet")]
    assert {s.option("learner") for s in online} == {"touch_offset"}
    assert {s.option("variation") for s in specs} == {"physics"}  # the offline baselines are evaluated alike
    assert any("touch_offset" in n and "physics" in n for n in notes)
    specs, _ = grid("table1", tasks=("sponge_flipping",), seeds=1, learner="two_level", variation="full")
    assert {s.option("learner") for s in specs if s.method == "tavi"} == {"two_level"}
    assert {s.option("variation") for s in specs} == {"full"}


def test_other_experiments_take_the_learner_and_variation_only_when_given():
    (spec, *_), _ = grid("frames", tasks=("peg_insertion",), seeds=1)
    assert spec.option("learner") is None and spec.option("variation") is None
    specs, _ = grid("frames", tasks=("peg_insertion",), seeds=1, learner="touch_offset", variation="physics")
    assert all(s.option("learner") == "touch_offset" and s.option("variation") == "physics" for s in specs)


def test_the_command_lines_choices_are_the_learners_and_regimes_that_exist():
    from tavi.experiments.cli import LEARNERS, VARIATIONS
    from tavi.learner.config import LEARNER_NAMES
    from tavi.tasks import VARIATIONS as TASK_VARIATIONS

    assert set(LEARNERS) == set(LEARNER_NAMES) and set(VARIATIONS) == set(TASK_VARIATIONS)


def test_frames_grid_runs_all_frames_as_an_option():
    specs, _ = grid("frames", tasks=("peg_insertion",), seeds=1)
    by_variant = {s.variant: s for s in specs}
    assert set(by_variant) == {"last10_vs_last1", "all_frames"}
    assert by_variant["all_frames"].option("episode_frames", "unset") is None
    assert by_variant["last10_vs_last1"].options == ()


@pytest.mark.parametrize("args, words", [
    (("nope",), "unknown experiment"),
    (("table1", ("no_such_task",)), "unknown task"),
    (("table1", None, 0), "--seeds"),
    (("table1", None, 1, -1), "--first-seed"),
])
def test_bad_experiment_settings_are_clear_errors(args, words):
    with pytest.raises(ValueError, match=words):
        grid(*args)


def test_table1_runs_a_subset_of_its_methods_when_asked():
    specs, _ = grid("table1", tasks=("peg_insertion",), seeds=1, methods=("tavi", "avi"))
    assert [s.method for s in specs] == ["avi", "tavi"]  # Table I's order
    with pytest.raises(ValueError, match="only table1"):
        grid("frames", seeds=1, methods=("tavi",))


@pytest.mark.parametrize("options, words", [({"learner": "nope"}, "--learner"), ({"variation": "nope"}, "--variation"),
                                            ({"methods": ("tavi", "ppo")}, "unknown method")])
def test_an_unknown_learner_or_regime_is_a_clear_error(options, words):
    with pytest.raises(ValueError, match=words):
        grid("table1", seeds=1, **options)


def test_local_grid_writes_the_tables_and_skips_finished_runs(tmp_path):
    calls = []

    def runner(spec, run_dir, quick):
        calls.append(spec.run_id)
        return fake_runner(spec, run_dir, quick)

    res = run_experiment("table1", tmp_path / "exp", tasks=("peg_insertion",), seeds=2, backend="local",
                         runner=runner, preparer=fake_preparer)
    assert len(calls) == len(TABLE1_METHODS) * 2 and not res.failed and not res.skipped
    out = tmp_path / "exp"
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == len(calls) and {r["status"] for r in rows} == {"done"}
    by = {r["method"]: r for r in rows}
    assert by["avi"]["reward_auroc_broken"] == "0.25" and by["tavi"]["reward_auroc"] == "0.9"
    assert by["tdex"]["reward_auroc"] == ""  # no reward: an offline method
    assert "0.90 (0.25)" in (out / "report.html").read_text()
    table = (out / "table.md").read_text()
    assert "| tavi | 8.5 ± 0.7 (2) · paper 8 |" in table  # seeds 0, 1: 8 and 9 of 10 (sample std)
    assert "paper 2" in table  # T-Dex on peg insertion
    assert (out / "plot.png").stat().st_size > 1000 and "plot.png" in (out / "report.html").read_text()
    again = run_experiment("table1", out, tasks=("peg_insertion",), seeds=2, backend="local", runner=runner,
                           preparer=fake_preparer)
    assert len(calls) == len(TABLE1_METHODS) * 2 and len(again.skipped) == len(calls)


def test_the_runs_of_a_task_and_seed_share_one_encoder_made_once(tmp_path):
    made, given = [], {}

    def preparer(key, shared_dir, quick):
        made.append((key.task, key.seed, key.image_loss))
        return fake_preparer(key, shared_dir, quick)

    def runner(spec, run_dir, quick):
        given[spec.run_id] = (spec.option("demo"), spec.option("image_encoder"))
        return fake_runner(spec, run_dir, quick)

    res = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=2, backend="local", runner=runner,
                         preparer=preparer)
    assert sorted(made) == [("peg_insertion", 0, "tavi"), ("peg_insertion", 1, "tavi")] and not res.failed
    for run_id, (demo, enc) in given.items():  # every method of a seed gets that seed's files
        seed = run_id.rsplit("_", 1)[1]
        assert enc == str(tmp_path / "shared" / "peg_insertion" / "tavi" / f"seed_{seed}" / "enc.pt")
        assert Path(enc).read_text() == f"peg_insertion {seed}" and demo.endswith(f"seed_{seed}/demos")
    for d in tmp_path.glob("peg_insertion/tdex/seed_*"):  # a rerun after deleting runs keeps the shared stage
        (d / "results.json").unlink()
    again = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=2, backend="local", runner=runner,
                           preparer=preparer)
    assert len(made) == 2 and len(again.ran) == 2
    specs, _ = grid("encoders", tasks=("peg_insertion",), seeds=1)
    made.clear()
    run_experiment("encoders", tmp_path / "enc", tasks=("peg_insertion",), seeds=1, backend="local", runner=runner,
                   preparer=preparer)
    assert sorted(m[2] for m in made) == sorted(s.option("image_loss") for s in specs)  # one per image loss


def test_a_failed_shared_stage_fails_its_runs_and_is_tried_again(tmp_path):
    def broken(key, shared_dir, quick):
        (shared_dir / "half").write_text("x")
        raise RuntimeError("no disk")

    res = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=1, backend="local",
                         runner=fake_runner, preparer=broken)
    assert len(res.failed) == len(TABLE1_METHODS) and all("no disk" in e for e in res.failed.values())
    assert not list(tmp_path.glob("peg_insertion/*/seed_0/results.json"))
    again = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=1, backend="local",
                           runner=fake_runner, preparer=fake_preparer)
    assert len(again.ran) == len(TABLE1_METHODS) and not again.failed
    assert not (tmp_path / "shared" / "peg_insertion" / "tavi" / "seed_0" / "half").exists()


def test_a_failed_run_is_reported_and_retried_next_time(tmp_path):
    def flaky(spec, run_dir, quick):
        if spec.method == "bet":
            raise RuntimeError("out of luck")
        return fake_runner(spec, run_dir, quick)

    res = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=1, backend="local", runner=flaky,
                         preparer=fake_preparer)
    assert list(res.failed) == ["peg_insertion/bet/seed_0"] and "out of luck" in res.failed["peg_insertion/bet/seed_0"]
    assert "failed" in (tmp_path / "report.html").read_text()
    again = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=1, backend="local",
                           runner=fake_runner, preparer=fake_preparer)
    assert again.ran == ["peg_insertion/bet/seed_0"] and not again.failed


def test_an_experiment_output_that_is_a_file_is_refused_before_any_run(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        run_experiment("table1", f, tasks=("peg_insertion",), seeds=1, backend="local", runner=fake_runner,
                       preparer=fake_preparer)


@pytest.mark.slow
def test_a_killed_experiment_resumes_without_rerunning_finished_runs(tmp_path):
    script = textwrap.dedent(f"""
        import json, sys, time
        from pathlib import Path
        from tavi.experiments import run_experiment
        def runner(spec, run_dir, quick):
            time.sleep(0.5)
            (run_dir / "results.json").write_text(json.dumps({{"success_rate": 0.5, "episodes": 10}}))
            return {{}}
        run_experiment("table1", {str(tmp_path)!r}, tasks=("peg_insertion",), seeds=1, backend="local",
                       runner=runner, share_encoders=False)
    """)
    import tavi

    src = str(Path(tavi.__file__).resolve().parents[1])  # this checkout's package, not an installed one
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(tmp_path.glob("*/*/*/results.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    done_before = {p: p.stat().st_mtime_ns for p in tmp_path.glob("*/*/*/results.json")}
    assert 2 <= len(done_before) < len(TABLE1_METHODS)
    res = run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=1, backend="local", runner=fake_runner,
                         preparer=fake_preparer)
    assert len(res.skipped) == len(done_before) and len(res.ran) == len(TABLE1_METHODS) - len(done_before)
    assert all(p.stat().st_mtime_ns == t for p, t in done_before.items())


@pytest.mark.slow
def test_the_grid_runs_on_two_local_ray_workers(tmp_path):
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        res = run_experiment("frames", tmp_path, tasks=("peg_insertion", "sponge_flipping"), seeds=1, workers=2,
                             runner=niceness_runner, preparer=fake_preparer)
    finally:
        ray.shutdown()
    assert len(res.ran) == 4 and not res.failed
    # the workers run at this process's priority (Ray's default would lower it by 15)
    assert {json.loads(p.read_text())["nice"] for p in tmp_path.glob("*/*/seed_0/results.json")} == {os.nice(0)}
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert {r["status"] for r in rows} == {"done"}


def test_the_experiment_report_renders_in_a_real_browser(tmp_path):
    from browser_check import check_page, require_chromium, screenshot_is_blank

    require_chromium()
    run_experiment("table1", tmp_path, tasks=("peg_insertion",), seeds=2, backend="local", runner=fake_runner,
                   preparer=fake_preparer)
    page = check_page(tmp_path / "report.html")
    assert page.console_errors == [] and page.failed_requests == []
    assert page.images and page.broken_media == []
    assert not screenshot_is_blank(page.screenshot) and page.text_length > 200
