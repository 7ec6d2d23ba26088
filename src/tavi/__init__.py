"""TAVI: tactile dexterity from visual incentives (Guzey et al., "See to Touch").

The package is laid out along the paper's pipeline:

- :mod:`tavi.robot`   the simulated Allegro hand on a Cartesian wrist, with 15 tactile pads and a camera;
- :mod:`tavi.tasks`   the paper's tasks: objects, placements, success tests, scripted experts;
- :mod:`tavi.envs`    the Gymnasium environment composing robot and task;
- :mod:`tavi.data`    the demonstration format and recording;
- :mod:`tavi.evaluation` policies run at fixed or random placements, success rates, videos.

``import tavi`` is light (no MuJoCo, no torch) and registers the Gymnasium ids of :data:`ENV_IDS`, so that
``gymnasium.make("tavi/PegInsertion-v0")`` works after it.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("tavi-dexterity")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

#: Gymnasium ids of the paper's tasks (``gymnasium.make("tavi/PegInsertion-v0")`` after ``import tavi``).
ENV_IDS = {"sponge_flipping": "tavi/SpongeFlipping-v0", "peg_insertion": "tavi/PegInsertion-v0"}


def _register_envs() -> None:
    """Register the ids by entry-point string: nothing heavy (MuJoCo, torch) is imported until ``make``."""
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    for task, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="tavi.envs.dexterous_env:TaviEnv", kwargs={"task": task})


_register_envs()


def __getattr__(name: str):
    """Lazy public API: ``tavi.load_policy(run_dir)`` imports the learner only when used."""
    if name == "load_policy":
        from .learner.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'tavi' has no attribute {name!r}")
