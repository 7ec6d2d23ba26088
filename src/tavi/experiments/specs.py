"""The paper's experiments as grids of runs: which runs each one makes, and the paper's numbers beside them.

A run is a :class:`RunSpec` — task, method, variant (a named set of settings that differ from the method's
defaults), seed. An experiment (:data:`EXPERIMENTS`) turns tasks and seeds into its runs; tasks that do not exist
in this simulation yet are left out of the grid (and said so), never faked.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Methods of the paper's Table I, in its column order (paper §IV-B).
TABLE1_METHODS = ("tdex", "bet", "tactile_only", "image_tactile_reward", "avi", "tavi")
#: Image encoders of the paper's Table II (``pretrained`` needs ImageNet weights given as a file).
ENCODERS = ("tavi", "contrastive", "joint", "byol", "bc", "pretrained")

#: The paper's success rates (of 10), per experiment, row key, task.
PAPER: dict[str, dict[str, dict[str, float]]] = {
    "table1": {
        "tdex": {"peg_insertion": 2, "sponge_flipping": 1, "eraser_turning": 2, "bowl_unstacking": 1,
                 "plier_picking": 0, "mint_opening": 4},
        "bet": {t: 0 for t in ("peg_insertion", "sponge_flipping", "eraser_turning", "bowl_unstacking",
                               "plier_picking", "mint_opening")},
        "tactile_only": {"peg_insertion": 6, "sponge_flipping": 8, "eraser_turning": 0, "bowl_unstacking": 5,
                         "plier_picking": 4, "mint_opening": 0},
        "image_tactile_reward": {"peg_insertion": 6, "sponge_flipping": 4, "eraser_turning": 2,
                                 "bowl_unstacking": 0, "plier_picking": 4, "mint_opening": 5},
        "avi": {"peg_insertion": 6, "sponge_flipping": 3, "eraser_turning": 0, "bowl_unstacking": 3,
                "plier_picking": 6, "mint_opening": 1},
        "tavi": {"peg_insertion": 8, "sponge_flipping": 8, "eraser_turning": 5, "bowl_unstacking": 9,
                 "plier_picking": 7, "mint_opening": 7},
    },
    "encoders": {
        "tavi": {"plier_picking": 7, "bowl_unstacking": 9, "sponge_flipping": 7, "peg_insertion": 8},
        "contrastive": {"plier_picking": 0, "bowl_unstacking": 7, "sponge_flipping": 2, "peg_insertion": 7},
        "joint": {"plier_picking": 4, "bowl_unstacking": 7, "sponge_flipping": 6, "peg_insertion": 5},
        "byol": {"plier_picking": 6, "bowl_unstacking": 5, "sponge_flipping": 9, "peg_insertion": 6},
        "bc": {"plier_picking": 0, "bowl_unstacking": 6, "sponge_flipping": 3, "peg_insertion": 6},
        "pretrained": {"plier_picking": 5, "bowl_unstacking": 6, "sponge_flipping": 2, "peg_insertion": 5},
    },
    "frames": {
        "all_frames": {"bowl_unstacking": 4, "peg_insertion": 5, "sponge_flipping": 6, "mint_opening": 0,
                       "plier_picking": 3, "eraser_turning": 0},
        "last10_vs_last1": {"bowl_unstacking": 9, "peg_insertion": 8, "sponge_flipping": 8, "mint_opening": 7,
                            "plier_picking": 7, "eraser_turning": 5},
    },
    # §IV-F gives one number per task, the success over its 3 new objects (peg 57 %, bowl 50 %): every new
    # object's cell shows it; the original object's is Table I's TAVI.
    "objects": {
        "original": {"peg_insertion": 8, "bowl_unstacking": 9},
        **{o: {"peg_insertion": 5.7} for o in ("square", "thick", "heavy")},
        **{o: {"bowl_unstacking": 5.0} for o in ("wide", "deep", "glazed")},
    },
    "camera": {
        "none": {"bowl_unstacking": 9}, "2cm": {"bowl_unstacking": 6}, "2-10cm": {"bowl_unstacking": 2},
        "12cm+rotation": {"bowl_unstacking": 1},
    },
}


@dataclass(frozen=True)
class RunSpec:
    """One run of a grid.

    Attributes:
        experiment: the experiment's name (``table1``...).
        task: task name.
        method: ``tavi``, ``avi``, ``tactile_only``, ``image_tactile_reward``, ``tdex`` or ``bet``.
        variant: the row of the experiment's table this run belongs to (for Table I the method itself).
        seed: the run's seed.
        options: settings that differ from the method's defaults, as ``(name, value)`` pairs:
            ``image_loss`` (an image-encoder objective), ``episode_frames`` / ``expert_frames`` (``None``: all),
            ``learner``, ``camera_shift`` (a :data:`tavi.tasks.camera.CAMERA_SHIFTS` name), ``object`` (one of the task's objects, trained on with the original object's demonstration).
    """

    experiment: str
    task: str
    method: str
    variant: str
    seed: int
    options: tuple[tuple[str, object], ...] = field(default_factory=tuple)

    @property
    def run_id(self) -> str:
        """The run's directory below the experiment's output: ``TASK/VARIANT/seed_S``."""
        return f"{self.task}/{self.variant}/seed_{self.seed}"

    def option(self, name: str, default=None):
        return dict(self.options).get(name, default)


#: The online learner of Table I's online methods: one whose policy sees the touch (the held-offset learner acts
#: from the first image only, so AVI would equal TAVI with it); the one with which TAVI beats AVI here.
TABLE1_LEARNER = "touch_offset"
#: Table I's variation regime: the paper-like one, in which the finger residual does the correcting.
TABLE1_VARIATION = "physics"


def _table1(tasks, seeds, learner: str | None = None, variation: str | None = None,
            methods: tuple[str, ...] | None = None, **_) -> list[RunSpec]:
    """Every method of Table I (or of ``methods``, in Table I's order) on every task and seed."""
    unknown = sorted(set(methods or ()) - set(TABLE1_METHODS))
    if unknown:
        raise ValueError(f"--methods: unknown method(s) {', '.join(unknown)}; Table I's: {', '.join(TABLE1_METHODS)}")
    common = (("variation", variation or TABLE1_VARIATION),)

    def opts(m):
        return common if m in ("tdex", "bet") else (("learner", learner or TABLE1_LEARNER),) + common
    chosen = [m for m in TABLE1_METHODS if not methods or m in methods]
    return [RunSpec("table1", t, m, m, s, opts(m)) for t in tasks for m in chosen for s in seeds]


def _given(**options) -> tuple[tuple[str, object], ...]:
    """The run options given on the command line (``learner``, ``variation``), as a spec's ``options``."""
    return tuple((k, v) for k, v in options.items() if v is not None)


def _encoders(tasks, seeds, pretrained_weights: str | None = None, learner: str | None = None,
              variation: str | None = None, **_) -> list[RunSpec]:
    specs = []
    for t in tasks:
        for e in ENCODERS:
            if e == "pretrained" and not pretrained_weights:
                continue
            opts = (("image_loss", e),) + ((("pretrained_weights", pretrained_weights),) if e == "pretrained" else ())
            opts += _given(learner=learner, variation=variation)
            specs += [RunSpec("encoders", t, "tavi", e, s, opts) for s in seeds]
    return specs


def _frames(tasks, seeds, learner: str | None = None, variation: str | None = None, **_) -> list[RunSpec]:
    extra = _given(learner=learner, variation=variation)
    return [RunSpec("frames", t, "tavi", v, s, opts + extra) for t in tasks for s in seeds
            for v, opts in (("last10_vs_last1", ()),
                            ("all_frames", (("episode_frames", None), ("expert_frames", None))))]


def _objects(tasks, seeds, learner: str | None = None, variation: str | None = None, **_) -> list[RunSpec]:
    """Every object of each task (the original first, then its new ones), TAVI with ``tavi run``'s default
    learner; each run trains and is evaluated on its object with the ORIGINAL object's expert demonstration (paper
    §IV-F). A task without object variants contributes its original object only."""
    from ..tasks import object_names

    extra = _given(learner=learner, variation=variation)
    return [RunSpec("objects", t, "tavi", o, s, (("object", o),) + extra) for t in tasks for o in object_names(t)
            for s in seeds]


def _camera(tasks, seeds, learner: str | None = None, variation: str | None = None, **_) -> list[RunSpec]:
    """TAVI with the camera moved (:data:`tavi.tasks.camera.CAMERA_SHIFTS`; the demos stay from the calibrated
    view), one row per shift; ``learner``: the online learner (default: ``tavi run``'s)."""
    from ..tasks.camera import CAMERA_SHIFTS

    extra = _given(learner=learner, variation=variation)
    return [RunSpec("camera", t, "tavi", v, s, (("camera_shift", v),) + extra)
            for t in tasks for v in CAMERA_SHIFTS for s in seeds]


def _needs(task: str):
    def make(tasks, seeds, **_):
        raise LookupError(f"needs the {task} task, which this simulation does not have yet")
    return make


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    tasks: tuple[str, ...]  # the tasks the paper ran it on
    make: object  # (tasks, seeds, **options) -> list[RunSpec]


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("table1", "Table I: TAVI and the baselines",
               ("peg_insertion", "sponge_flipping", "eraser_turning", "bowl_unstacking", "plier_picking",
                "mint_opening"), _table1),
    Experiment("encoders", "Table II: image encoders inside TAVI",
               ("plier_picking", "bowl_unstacking", "sponge_flipping", "peg_insertion"), _encoders),
    Experiment("frames", "Table III: frames in the OT reward",
               ("bowl_unstacking", "peg_insertion", "sponge_flipping", "mint_opening", "plier_picking",
                "eraser_turning"), _frames),
    Experiment("camera", "Table IV: camera views (bowl unstacking)", ("bowl_unstacking",), _camera),
    Experiment("objects", "§IV-F: new objects (peg insertion, bowl unstacking)", ("peg_insertion", "bowl_unstacking"),
               _objects),
)}


def grid(name: str, tasks: tuple[str, ...] | None = None, seeds: int = 3, first_seed: int = 0,
         **options) -> tuple[list[RunSpec], list[str]]:
    """The runs of experiment ``name`` on ``tasks`` (default: the paper's tasks of that experiment) and seeds
    ``first_seed .. first_seed+seeds-1``; returns ``(specs, notes)``, the notes naming the tasks left out because
    they do not exist here, and the learner and variation regime the runs use.

    Options: ``methods`` (table1: a subset of its methods), ``learner`` (the online methods' learner; default
    Table I's :data:`TABLE1_LEARNER`, for the others ``tavi run``'s), ``variation`` (``full`` or ``physics``;
    default Table I's :data:`TABLE1_VARIATION`, for the others ``tavi run``'s), ``pretrained_weights`` (the encoders
    experiment).

    Raises:
        ValueError: unknown experiment, task, learner or variation, ``seeds < 1``, ``first_seed < 0``, or an
            experiment that cannot run here at all.
    """
    from ..learner.config import LEARNER_NAMES
    from ..tasks import TASK_NAMES, VARIATIONS

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if first_seed < 0:
        raise ValueError(f"--first-seed must be at least 0, got {first_seed}")
    if options.get("learner") is not None and options["learner"] not in LEARNER_NAMES:
        raise ValueError(f"--learner: unknown learner {options['learner']!r}; known: {', '.join(LEARNER_NAMES)}")
    if options.get("variation") is not None and options["variation"] not in VARIATIONS:
        raise ValueError(f"--variation: expected one of {', '.join(VARIATIONS)}, got {options['variation']!r}")
    exp = EXPERIMENTS[name]
    wanted = tuple(tasks) if tasks else exp.tasks
    unknown = [t for t in wanted if t not in exp.tasks and t not in TASK_NAMES]
    if unknown:
        raise ValueError(f"unknown task(s) {unknown}; the {name} experiment uses {', '.join(exp.tasks)}")
    present = tuple(t for t in wanted if t in TASK_NAMES)
    notes = [f"{t}: not in this simulation yet, left out of the grid" for t in wanted if t not in TASK_NAMES]
    if not present:
        raise ValueError(f"experiment {name}: none of its tasks ({', '.join(wanted)}) exists in this simulation yet")
    if options.get("methods") is not None and name != "table1":
        raise ValueError(f"--methods: only table1 has methods to choose from, not {name}")
    try:
        specs = exp.make(present, list(range(first_seed, first_seed + seeds)), **options)
    except LookupError as e:
        raise ValueError(f"experiment {name} {e}") from None
    online = [s for s in specs if s.method not in ("tdex", "bet")]
    if online and any(s.option("learner") or s.option("variation") for s in specs):
        learners = sorted({str(s.option("learner", "tavi run's default")) for s in online})
        variations = sorted({str(s.option("variation", "tavi run's default")) for s in specs})
        notes.append(f"online methods' learner: {', '.join(learners)}; variation regime: {', '.join(variations)}")
    return specs, notes
