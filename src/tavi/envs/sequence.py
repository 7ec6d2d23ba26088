"""A long-horizon sequence scene (paper §IV-G): several tasks' objects on one table, done one after another.

Each task keeps its own frame: its objects, its camera and its policy's actions and observations are those of the
task's own scene moved by a fixed *station* offset on the table. Stage k of an episode starts with the hand at the
task's home pose at station k (the arm moves there from wherever the previous stage left it, through a clearance
height, and settles) and lasts the task's ``episode_length`` control steps; its success is the task's own success
test, run on the task's own scene (:meth:`Station.success`) with the hand's and the task's objects' state copied
from the sequence (other stations' objects are not in it). Nothing is reset between stages: whatever the hand did
at one station stays done.

What a stage's policy sees, with ``isolate_views`` (the default): the task's camera at the station, the scene's
light moved with it, the task's own table extent, and none of the other stations' objects (they are there
physically, the camera does not show them), so that the first image of a stage is the image the task's policy saw
in training, up to where the hand settled. Without it, one table, one light and every object are visible.

The action of a stage is the task's (23 absolute targets, task frame): the environment adds the station offset to
the palm position (dims 16, 17). ``arm_pose`` in the observation is in the task frame too.

Why here and not in ``tavi.tasks``: a sequence is not a task of the registry (``tavi.tasks`` imports every module
of its package as a task); like :mod:`tavi.envs.scene`, it composes a scene from tasks.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from .._mujoco import mujoco
from ..tasks import Condition, Placement, Task, make_task
from ..tasks.base import ExpertPlan, TaskConfig
from .dexterous_env import TaviEnv
from .scene import CONTROL_HZ, _camera_xml, build_model, build_scene_xml

#: The paper's long-horizon sequence (§IV-G): flip the sponge, pick the pliers, open the mint box.
DEFAULT_SEQUENCE: tuple[str, ...] = ("sponge_flipping", "plier_picking", "mint_opening")
#: Station offsets (m, world x, y) of the three default stages: the sponge at −y, the mint box at +y, the pliers
#: (and their tray) between them at +x; 0.3-0.44 m apart, so that a task's hand stays clear of the other stations'
#: objects (docs/tasks.md, "Long-horizon sequence": 0.18 m apart, the privileged experts failed stages that they
#: pass alone) and every expert's palm stays inside the workspace.
DEFAULT_OFFSETS: tuple[tuple[float, float], ...] = ((-0.12, -0.22), (0.10, 0.0), (-0.12, 0.22))
#: The palm's height (m) above which the arm moves between stations.
CLEARANCE = 0.30
#: Arm speed (m per control step) between stations, and control steps the hand then holds the home pose (settle).
TRANSIT_STEP = 0.03
SETTLE_STEPS = 5


def _parse(xml: str) -> list[ET.Element]:
    return list(ET.fromstring(f"<root>{xml}</root>"))


class Station:
    """One stage of a sequence: a task, where its frame sits on the sequence's table (``offset``, m, world x, y),
    and the task's own scene, on which its success test runs."""

    def __init__(self, task: Task, offset: tuple[float, float], index: int):
        self.task = task
        self.offset = np.array([float(offset[0]), float(offset[1])])
        self.index = index
        self.prefix = f"station{index}_"
        # The task's own scene (its success test reads the state there, in the task's frame).
        self._model = build_model(task)
        self._data = mujoco.MjData(self._model)
        self._map: list[tuple[int, int, int, bool]] = []  # (qpos adr here, adr in the sequence, size, free joint)

    @property
    def config(self) -> TaskConfig:
        return self.task.config

    def bind(self, model) -> None:
        """Map each joint of the task's own scene to the same-named joint of the sequence's ``model``."""
        m = self._model
        self._map = []
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) if name else -1
            if jid < 0:
                raise ValueError(f"sequence: joint {j} ({name!r}) of task {self.task.name} has no counterpart in "
                                 "the sequence scene (every task joint must be named)")
            size = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}.get(int(m.jnt_type[j]), 1)
            self._map.append((int(m.jnt_qposadr[j]), int(model.jnt_qposadr[jid]), size,
                              int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)))

    def to_world(self, placement: Placement) -> Placement:
        return Placement(placement.x + self.offset[0], placement.y + self.offset[1], placement.yaw)

    def local_state(self, data) -> None:
        """Copy the sequence's state (hand and this task's objects) into the task's own scene, in its frame."""
        d = self._data
        for a, b, n, free in self._map:
            d.qpos[a : a + n] = data.qpos[b : b + n]
            if free:
                d.qpos[a : a + 2] -= self.offset
        mujoco.mj_forward(self._model, d)

    def success(self, data) -> bool:
        """The task's own success test on the sequence's current state (``data``)."""
        self.local_state(data)
        return bool(self.task.success(self._model, self._data))


class _Composite(Task):
    """The sequence's scene for :func:`build_scene_xml`: every station's objects in a ``<frame>`` at its offset,
    with the station's own camera and (``isolate_views``) a view-only copy of the table. Its stage-dependent
    behaviour (physics, breaking) is the current station's. Not a registered task."""

    def __init__(self, stations: list[Station], isolate_views: bool):
        super().__init__(replace(stations[0].config, name="sequence", episode_length=10**9, object_body=""))
        self.stations = stations
        self.isolate_views = isolate_views
        self.conditions: list[Condition] = []
        self.current = 0
        #: names of each station's geoms (filled by :meth:`objects_xml`)
        self.geom_names: list[set[str]] = [set() for _ in stations]
        # The scene's table, copied (view only) into every station's frame.
        root = ET.fromstring(build_scene_xml(stations[0].task))
        self._table = next(g for g in root.iter("geom") if g.get("name") == "table")

    def objects_xml(self) -> str:
        out = []
        for s in self.stations:
            elements = _parse(s.task.objects_xml())
            if self.isolate_views:
                t = ET.Element("geom", dict(self._table.attrib))
                t.set("name", f"{s.prefix}table_view")
                t.set("contype", "0")
                t.set("conaffinity", "0")
                elements.insert(0, t)
            for i, g in enumerate(e for el in elements for e in el.iter("geom")):
                if not g.get("name"):
                    g.set("name", f"{s.prefix}geom{i}")
                self.geom_names[s.index].add(g.get("name"))
            cam = ET.fromstring(_camera_xml(s.config.camera))
            cam.set("name", f"{s.prefix}camera")
            elements.append(cam)
            frame = ET.Element("frame", {"pos": f"{s.offset[0]:.6g} {s.offset[1]:.6g} 0"})
            frame.extend(elements)
            out.append(ET.tostring(frame, encoding="unicode"))
        return "".join(out)

    def actuators_xml(self) -> str:
        return "".join(s.task.actuators_xml() for s in self.stations)

    def place_objects(self, model, data, placement: Placement) -> None:
        for s, c in zip(self.stations, self.conditions):
            s.task.place_objects(model, data, s.to_world(c.placement))

    def apply_physics(self, model, physics) -> None:
        for s, c in zip(self.stations, self.conditions):
            s.task.apply_physics(model, c.physics)

    def success(self, model, data) -> bool:
        return self.stations[self.current].success(data)

    def expert(self, placement: Placement, physics=None) -> ExpertPlan:
        raise NotImplementedError("a sequence has one expert per stage (its task's)")

    def mark_broken(self, model) -> None:
        self.stations[self.current].task.mark_broken(model)


class SequenceEnv(TaviEnv):
    """Several tasks on one table, one stage after another (module docstring).

    Args:
        tasks: task names (or :class:`~tavi.tasks.Task` objects), in order.
        offsets: station offset (m, world x, y) of each task; default :data:`DEFAULT_OFFSETS` for three tasks.
        variation: each task's variation regime (a name, or one per task) when ``tasks`` are names.
        image_size, render_image, render_mode, render_size: as :class:`TaviEnv`.
        isolate_views: each stage's camera shows only its own station (module docstring).

    Use: :meth:`reset_sequence` with one :class:`~tavi.tasks.Condition` per stage (task frame), then for each
    stage :meth:`begin_stage` (returns the stage's first observation and info) and :meth:`step` until truncated.
    """

    def __init__(
        self,
        tasks=DEFAULT_SEQUENCE,
        offsets: tuple[tuple[float, float], ...] | None = None,
        variation: str | tuple[str, ...] = "full",
        image_size: int = 84,
        render_image: bool = True,
        render_mode: str | None = None,
        render_size: int = 256,
        isolate_views: bool = True,
    ):
        tasks = list(tasks)
        if not tasks:
            raise ValueError("sequence: at least one task")
        variations = (variation,) * len(tasks) if isinstance(variation, str) else tuple(variation)
        if len(variations) != len(tasks):
            raise ValueError(f"sequence: {len(variations)} variations for {len(tasks)} tasks")
        if offsets is None:
            if len(tasks) != len(DEFAULT_OFFSETS):
                raise ValueError(f"sequence: give the station offsets of {len(tasks)} tasks (the default is for "
                                 f"{len(DEFAULT_OFFSETS)})")
            offsets = DEFAULT_OFFSETS
        if len(offsets) != len(tasks):
            raise ValueError(f"sequence: {len(offsets)} station offsets for {len(tasks)} tasks")
        objs = [make_task(t, variation=v) if isinstance(t, str) else t for t, v in zip(tasks, variations)]
        self.stations = [Station(t, o, i) for i, (t, o) in enumerate(zip(objs, offsets))]
        self.composite = _Composite(self.stations, isolate_views)
        self.isolate_views = isolate_views
        super().__init__(self.composite, image_size=image_size, render_image=render_image,
                         render_mode=render_mode, render_size=render_size)
        m = self.model
        for s in self.stations:
            s.bind(m)
        self._front = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "front")
        self._light0 = m.light_pos.copy()
        self._rgba0 = m.geom_rgba.copy()
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
        self._station_geoms = [np.array([n in self.composite.geom_names[s.index] for n in names])
                               for s in self.stations]
        self._table_geom = names.index("table")
        self.stage = 0
        self.conditions: list[Condition] = []

    # ------------------------------------------------------------------------------------------------ episodes
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a sequence: ``options={"conditions": [c0, c1, ...]}`` (one per stage, task frame), or each
        stage's task samples one from the seed. The hand starts at stage 0's home pose at its station; call
        :meth:`begin_stage` next."""
        options = options or {}
        conds = options.get("conditions")
        if conds is None:
            rng = np.random.default_rng(seed)
            conds = [s.task.sample_condition(rng) for s in self.stations]
        conds = list(conds)
        if len(conds) != len(self.stations) or not all(isinstance(c, Condition) for c in conds):
            raise ValueError(f"sequence reset: 'conditions' must be {len(self.stations)} tavi.tasks.Condition")
        self.conditions = conds
        # Each stage's placement gets its task's jitter drawn as a TaviEnv reset with this seed draws it, so that a
        # stage starts from the very placement that TaviEnv.reset(seed=seed, options={"condition": c}) would give.
        jittered = [Condition(s.task.jitter(c.placement, gym.utils.seeding.np_random(seed)[0]), c.physics)
                    for s, c in zip(self.stations, conds)]
        self.composite.conditions = jittered
        self.composite.current = 0
        s0 = self.stations[0]
        self.config = replace(self.composite.config, home_arm=tuple(self._world_arm(s0, s0.config.home_arm)),
                              home_joints=s0.config.home_joints)
        self.stage = -1
        obs, info = super().reset(seed=seed, options={"condition": Condition(conds[0].placement, None)})
        self._rgba0 = self.model.geom_rgba.copy()  # after the hidden physics, before any breaking
        return obs, info

    def begin_stage(self, k: int) -> tuple[dict, dict]:
        """Move the arm to stage ``k``'s home pose at its station (a scripted transit through
        :data:`CLEARANCE`, then :data:`SETTLE_STEPS` still steps), point the camera at the station, and start the
        stage's step count. Returns the stage's first observation and info (task frame)."""
        if not 0 <= k < len(self.stations):
            raise ValueError(f"stage must be in [0, {len(self.stations)}), got {k}")
        s = self.stations[k]
        self.composite.current = k
        self.stage = k
        self._object = -1  # nothing breaks in transit
        self._break_force = math.inf
        self.broken = False
        self._transit(s)
        c = self.composite.conditions[k]
        self.config = s.config
        self._object = s.task.object_body_id(self.model) if s.config.object_body else -1
        self._break_force = c.physics.break_force if c.physics is not None else math.inf
        self.placement, self.requested_placement = c.placement, self.conditions[k].placement
        self.condition = Condition(self.conditions[k].placement, c.physics)
        self._view(k)
        self._step = 0
        return self._observation(), self._info()

    def _world_arm(self, s: Station, arm) -> np.ndarray:
        a = np.array(arm, dtype=float)
        a[:2] += s.offset
        return a

    def _transit(self, s: Station) -> None:
        home = self._world_arm(s, s.config.home_arm)
        home[3:] /= np.linalg.norm(home[3:])
        joints = np.asarray(s.config.home_joints, dtype=float)
        cur = self._target.copy()
        z = max(CLEARANCE, cur[18], home[2])
        up = np.concatenate([joints, cur[16:18], [z], cur[19:]])
        over = np.concatenate([joints, home[:2], [z], home[3:]])
        down = np.concatenate([joints, home])
        keys, t = [cur], [0.0]
        for a, b in ((cur, up), (up, over), (over, down)):
            n = max(1, int(np.ceil(np.linalg.norm(b[16:19] - a[16:19]) / TRANSIT_STEP)))
            keys.append(b)
            t.append(t[-1] + n / CONTROL_HZ)
        plan = ExpertPlan(np.array(t), np.array(keys))
        steps = int(round(t[-1] * CONTROL_HZ)) + SETTLE_STEPS
        render, self.render_image = self.render_image, False  # no image in transit
        try:
            for i in range(steps):
                TaviEnv.step(self, plan.action((i + 1) / CONTROL_HZ))
        finally:
            self.render_image = render

    def _view(self, k: int) -> None:
        """Point the ``front`` camera at station ``k`` (its task's camera there), and with ``isolate_views`` move
        the light with it and show only that station's objects and table."""
        m, s = self.model, self.stations[k]
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, f"{s.prefix}camera")
        m.cam_pos[self._front], m.cam_quat[self._front] = m.cam_pos[cam], m.cam_quat[cam]
        m.cam_fovy[self._front] = m.cam_fovy[cam]
        rgba = m.geom_rgba
        if self.isolate_views:
            m.light_pos[:] = self._light0
            m.light_pos[:, :2] += s.offset
            for j, mine in enumerate(self._station_geoms):
                if j != k:
                    rgba[mine, 3] = 0.0
                else:
                    rgba[mine, 3] = self._rgba0[mine, 3]
            rgba[self._table_geom, 3] = 0.0
        mujoco.mj_forward(m, self.data)

    def step(self, action):
        """One control step of the current stage: ``action`` in the task's frame."""
        if self.stage < 0:
            raise RuntimeError("call begin_stage(k) after reset")
        a = np.array(action, dtype=np.float64, copy=True)
        if a.shape == (23,):
            a[16:18] += self.stations[self.stage].offset
        return super().step(a)

    def _observation(self) -> dict[str, np.ndarray]:
        obs = super()._observation()
        if self.stage >= 0:
            obs["arm_pose"][:2] -= self.stations[self.stage].offset.astype(np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        info = super()._info() if self.stage >= 0 else {"success": False, "broken": False, "step": self._step}
        info["stage"] = self.stage
        return info

    @property
    def target(self) -> np.ndarray:
        t = self._target.copy()
        if self.stage >= 0:
            t[16:18] -= self.stations[self.stage].offset
        return t
