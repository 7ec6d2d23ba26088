"""Running an experiment's grid: one Ray task per run, each in its own directory, finished runs skipped.

``run_experiment`` starts a local Ray instance (no setup needed) or joins a cluster at ``address``; each run is one
Ray task asking for ``cpus_per_run`` CPUs (1 by default), so a cluster with more cores runs more of the grid at
once. A run is finished when its ``results.json`` exists: those are skipped, so an experiment that was killed
resumes where it stopped (a run that was cut off mid-way is started again from scratch). After every finished run
the experiment's ``results.csv``, ``table.md``, ``plot.png`` and ``report.html`` are rewritten from all the runs'
``results.json`` files.

The runs of one task and seed share their demonstrations and image encoder (``share_encoders``): every method of
``tavi run`` would record the same demonstrations and train the same encoder from the same seed, so one Ray task
per (task, seed, image loss) makes them once into ``OUT/shared/TASK/LOSS/seed_S/`` (finished when its
``shared.json`` exists), and that cell's runs start when it is done, each given the demonstrations and the encoder
(``tavi run --demo DIR --image-encoder FILE``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from ..io import atomic_file, check_output_dir
from .report import write_experiment_outputs
from .specs import RunSpec, grid

log = logging.getLogger(__name__)

RESULTS = "results.json"

SHARED = "shared.json"

#: (spec, run_dir, quick) -> the run's results dict (it writes ``run_dir/results.json`` itself).
Runner = Callable[[RunSpec, Path, bool], dict]


@dataclass(frozen=True)
class SharedKey:
    """What the runs of a grid share: the demonstrations and image encoder of one task, seed and image loss."""

    task: str
    seed: int
    image_loss: str = "tavi"
    pretrained_weights: str | None = None

    @classmethod
    def of(cls, spec: RunSpec) -> "SharedKey":
        return cls(spec.task, spec.seed, str(spec.option("image_loss", "tavi")), spec.option("pretrained_weights"))

    @property
    def dir_id(self) -> str:
        """Its directory below the experiment's output: ``shared/TASK/LOSS/seed_S``."""
        return f"shared/{self.task}/{self.image_loss}/seed_{self.seed}"


#: (key, shared_dir, quick) -> the run options it made: ``{"demo": DIR, "image_encoder": FILE}``.
Preparer = Callable[[SharedKey, Path, bool], dict]


def prepare_shared(key: SharedKey, shared_dir: Path, quick: bool) -> dict:
    """The demonstrations and image encoder of ``key``, made as ``tavi run`` makes them
    (:func:`tavi.pipeline.record_demos`, :func:`tavi.pipeline.train_image_encoder`), into ``shared_dir``."""
    from ..pipeline import record_demos, train_image_encoder

    demos = record_demos(key.task, shared_dir / "demos", key.seed, quick)
    enc = train_image_encoder(key.task, demos, shared_dir / "encoders", key.seed, quick, key.image_loss,
                              key.pretrained_weights)
    return {"demo": str((shared_dir / "demos").resolve()), "image_encoder": str(Path(enc["path"]).resolve())}


def _prepare_one(key: SharedKey, shared_dir: str, quick: bool, preparer: Preparer) -> dict:
    """Body of one shared-stage task: the key's files (made again if a previous try was cut off)."""
    path = Path(shared_dir)
    if (path / SHARED).is_file():
        return {"status": "done", "options": json.loads((path / SHARED).read_text())}
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    try:
        options = preparer(key, path, quick)
    except Exception as e:  # its runs fail with this reason, and it is tried again next time
        return {"status": "failed", "error": f"shared demos and encoder ({key.dir_id}): {type(e).__name__}: {e}",
                "traceback": traceback.format_exc()}
    with atomic_file(path / SHARED) as tmp:
        tmp.write_text(json.dumps(options, indent=2) + "\n")
    return {"status": "done", "options": options}


def run_spec(spec: RunSpec, run_dir: Path, quick: bool) -> dict:
    """Run one spec as ``tavi run`` would (``tavi run --method M --seed S [--quick]`` and the spec's options):
    ``tdex``/``bet`` fit offline on the demos, every other method is the TAVI pipeline with the method's inputs."""

    from ..learner.config import TrainConfig
    from ..pipeline import RunConfig, quick_train_config, run_main

    opts = dict(spec.options)
    train = replace(quick_train_config() if quick else TrainConfig(), task=spec.task, seed=spec.seed,
                    method=spec.method,
                    **{k: opts[k] for k in ("episode_frames", "expert_frames", "learner", "object", "camera_shift",
                                             "variation", "demo", "image_encoder") if k in opts})
    return run_main(RunConfig(train=train, out=str(run_dir), quick=quick, progress=False,
                              image_loss=opts.get("image_loss", "tavi"),
                              pretrained_weights=opts.get("pretrained_weights")))


def _run_one(spec: RunSpec, run_dir: str, quick: bool, runner: Runner, shared: dict | None = None) -> dict:
    """Body of one grid task (in a Ray worker or in-process): a fresh run directory, the run, its results;
    ``shared``: the outcome of its shared stage (:func:`_prepare_one`), whose options the run is given."""
    if shared is not None:
        if shared["status"] != "done":
            return {"status": "failed", "error": shared["error"], "traceback": shared.get("traceback", "")}
        spec = replace(spec, options=spec.options + tuple(sorted(shared["options"].items())))
    path = Path(run_dir)
    if path.exists():  # a run cut off mid-way: start it again
        shutil.rmtree(path)
    path.mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        res = runner(spec, path, quick)
    except Exception as e:  # the grid goes on; the run is retried next time
        return {"status": "failed", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(),
                "wall_s": round(time.perf_counter() - t0, 1)}
    if not (path / RESULTS).is_file():
        return {"status": "failed", "error": f"the run wrote no {RESULTS}"}
    return {"status": "done", "results": res}


@dataclass
class ExperimentResult:
    out: Path
    specs: list[RunSpec]
    skipped: list[str] = field(default_factory=list)  # run ids finished before this call
    ran: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # run id -> error
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"out": str(self.out), "runs": len(self.specs), "skipped": len(self.skipped), "ran": len(self.ran),
                "failed": self.failed, "notes": self.notes, "wall_s": round(self.wall_s, 1),
                "files": [str(self.out / f) for f in ("results.csv", "table.md", "plot.png", "report.html")]}


def _start_ray(address: str | None, workers: int | None):
    import ray

    if ray.is_initialized():
        return ray
    kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address:
        ray.init(address=address, **kwargs)
    else:  # local workers import the same tavi as this process (an installed one or a checkout's src/)
        src = str(Path(__file__).resolve().parents[2])
        path = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH", "")) if p)
        # the runs are the work, not background jobs: Ray's workers at this process's priority (Ray's default
        # lowers them by 15, so other jobs on a shared machine starve them)
        ray.init(num_cpus=workers or os.cpu_count() or 1, runtime_env={"env_vars": {"PYTHONPATH": path}},
                 _system_config={"worker_niceness": 0}, **kwargs)
    return ray


def run_experiment(name: str, out: str | os.PathLike, tasks: tuple[str, ...] | None = None, seeds: int = 3,
                   first_seed: int = 0, quick: bool = False, address: str | None = None, workers: int | None = None,
                   backend: str = "ray", runner: Runner = run_spec, cpus_per_run: float = 1.0,
                   progress: bool = True, share_encoders: bool = True, preparer: Preparer = prepare_shared,
                   **options) -> ExperimentResult:
    """Run (or resume) the grid of experiment ``name`` into ``out``.

    Args:
        tasks: the tasks (default: those of the paper's experiment that exist here).
        seeds: how many seeds per cell: ``first_seed .. first_seed+seeds-1``.
        quick: every run at its ``--quick`` size.
        address: a Ray cluster to join (``ray start --head`` on one machine, ``ray start --address=HEAD:6379``
            on the others; then ``--address HEAD:6379``); default: a local Ray instance with ``workers`` CPUs.
        backend: ``"ray"``, or ``"local"`` (in this process, one run after another; no Ray needed).
        runner: what runs one spec (default :func:`run_spec`).
        progress: a bar of the finished runs on stderr (a terminal only).
        share_encoders: one set of demonstrations and image encoder per (task, seed, image loss), made by
            ``preparer`` (default :func:`prepare_shared`) before that cell's runs, which are given them; False:
            every run makes its own, as a lone ``tavi run`` does.
        options: experiment options (``learner``, ``variation``, ``pretrained_weights``: :func:`~.specs.grid`).
    """
    if backend not in ("ray", "local"):
        raise ValueError(f"backend must be 'ray' or 'local', got {backend!r}")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    specs, notes = grid(name, tasks, seeds, first_seed=first_seed, **options)
    out = check_output_dir(out, existing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    result = ExperimentResult(out, specs, notes=notes)
    t0 = time.perf_counter()
    pending = []
    for s in specs:
        if (out / s.run_id / RESULTS).is_file():
            result.skipped.append(s.run_id)
        else:
            pending.append(s)
    log.info("experiment %s: %d runs, %d finished before, %d to run", name, len(specs), len(result.skipped),
             len(pending))
    write_experiment_outputs(out, name, specs, notes)
    from .._progress import progress_bar

    bar = progress_bar(total=len(pending), enabled=progress, desc=f"experiment {name}", unit="run")

    def finished(spec: RunSpec, outcome: dict) -> None:
        bar.update(1)
        if outcome["status"] == "done":
            result.ran.append(spec.run_id)
            log.info("experiment %s: %s done", name, spec.run_id)
        else:
            result.failed[spec.run_id] = outcome["error"]
            log.warning("experiment %s: %s failed: %s\n%s", name, spec.run_id, outcome["error"],
                        outcome.get("traceback", ""))
        write_experiment_outputs(out, name, specs, notes, failed=result.failed)

    keys = sorted({SharedKey.of(s) for s in pending}, key=lambda k: k.dir_id) if share_encoders else []
    if keys:
        log.info("experiment %s: %d shared sets of demonstrations and image encoder (%s)", name, len(keys),
                 ", ".join(k.dir_id for k in keys))
    if pending and backend == "local":
        shared = {k: _prepare_one(k, str(out / k.dir_id), quick, preparer) for k in keys}
        for s in pending:
            finished(s, _run_one(s, str(out / s.run_id), quick, runner, shared.get(SharedKey.of(s))))
    elif pending:
        ray = _start_ray(address, workers)
        prepare = ray.remote(num_cpus=cpus_per_run, max_retries=0)(_prepare_one)
        # a run's task takes its cell's shared stage as an argument: Ray starts it once that stage is done
        shared = {k: prepare.remote(k, str(out / k.dir_id), quick, preparer) for k in keys}
        remote = ray.remote(num_cpus=cpus_per_run, max_retries=0)(_run_one)
        futures = {remote.remote(s, str(out / s.run_id), quick, runner, shared.get(SharedKey.of(s))): s
                   for s in pending}
        while futures:
            done, _ = ray.wait(list(futures), num_returns=1)
            for f in done:
                spec = futures.pop(f)
                try:
                    outcome = ray.get(f)
                except Exception as e:  # the worker died (killed, out of memory)
                    outcome = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
                finished(spec, outcome)
    bar.close()
    result.wall_s = time.perf_counter() - t0
    with atomic_file(out / "experiment.json") as tmp:
        tmp.write_text(json.dumps({"experiment": name, **result.to_dict()}, indent=2) + "\n")
    return result
