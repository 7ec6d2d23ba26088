"""The per-method cost benchmark: one run per Table I method, its stages from results.json, resumable."""

import importlib
import json

import pytest

from tavi.bench.method_cost import method_cost, table
from tavi.experiments.specs import TABLE1_METHODS


def _fake_runs(monkeypatch, calls):
    def run_spec(spec, run_dir, quick):
        calls.append((spec.method, spec.seed, quick, dict(spec.options).get("learner")))
        (run_dir / "encoders").mkdir()
        res = {"wall_s": 10.0, "demo_s": 1.0, "encoder_s": 2.0, "eval_s": 3.0, "successes": 1, "episodes": 10,
               **({"fit_s": 4.0} if spec.method in ("tdex", "bet") else {"train_s": 3.5})}
        (run_dir / "results.json").write_text(json.dumps(res))
        return res
    # the module (the package's `grid` is the function of the same name)
    monkeypatch.setattr(importlib.import_module("tavi.experiments.grid"), "run_spec", run_spec)


def test_one_run_per_method_split_into_stages_and_resumed(monkeypatch, tmp_path):
    calls = []
    _fake_runs(monkeypatch, calls)
    res = method_cost("peg_insertion", tmp_path / "c", quick=True)
    assert [c[0] for c in calls] == list(TABLE1_METHODS) and all(c[2] for c in calls)
    assert {c[3] for c in calls if c[0] not in ("tdex", "bet")} == {"touch_offset"}  # Table I's learner
    rows = {r["method"]: r for r in res["rows"]}
    assert rows["bet"]["train_s"] == 4.0 and rows["bet"]["other_s"] == 0.0
    assert rows["tavi"]["train_s"] == 3.5 and rows["tavi"]["other_s"] == 0.5
    assert res["total_s"] == 60.0 and all(r["measured_now"] for r in rows.values())
    assert (tmp_path / "c" / "method_cost.md").read_text().startswith("| method (peg_insertion, --quick)")
    assert "| bet | 10 | 1 | 2 | 4 | 3 | 0 |" in table(res) and "| 1/10 |" in table(res)
    assert all(r["cpu_s"] is not None and r["cpu_s"] >= 0 for r in res["rows"])
    assert json.loads((tmp_path / "c" / "tavi" / "cost.json").read_text())["cpu_s"] >= 0
    # again: every run is finished, so nothing runs; a run cut off mid-way runs again
    (tmp_path / "c" / "bet" / "results.json").unlink()
    calls.clear()
    res = method_cost("peg_insertion", tmp_path / "c", quick=True)
    assert [c[0] for c in calls] == ["bet"]
    assert [r["method"] for r in res["rows"] if r["measured_now"]] == ["bet"]


def test_bad_methods_and_foreign_directories_are_refused(monkeypatch, tmp_path):
    _fake_runs(monkeypatch, [])
    with pytest.raises(ValueError, match="unknown method"):
        method_cost("peg_insertion", tmp_path / "c", methods=("tavi", "nope"))
    (tmp_path / "d" / "tdex").mkdir(parents=True)
    (tmp_path / "d" / "tdex" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a run of this benchmark"):
        method_cost("peg_insertion", tmp_path / "d", methods=("tdex",))
    assert (tmp_path / "d" / "tdex" / "notes.txt").is_file()
