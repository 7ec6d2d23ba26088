"""TAVI: tactile dexterity from visual incentives (Guzey et al., "See to Touch").

The package is laid out along the paper's pipeline:

- :mod:`tavi.robot`   the simulated Allegro hand on a Cartesian wrist, with 15 tactile pads and a camera;
- :mod:`tavi.tasks`   the paper's tasks: objects, placements, success tests, scripted experts;
- :mod:`tavi.envs`    the Gymnasium environment composing robot and task;
- :mod:`tavi.data`    the demonstration format and recording;
- :mod:`tavi.evaluation` policies run at fixed or random placements, success rates, videos.

``import tavi`` registers the Gymnasium ids of every registered task (:data:`ENV_IDS`, derived from the task
registry: a new task needs no edit here), so that ``gymnasium.make("tavi/PegInsertion-v0")`` works after it; it
imports MuJoCo (through :mod:`tavi._mujoco`, which configures headless rendering first) but not torch.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("tavi-dexterity")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

from .envs import ENV_IDS  # noqa: E402  (registers the ids)


def __getattr__(name: str):
    """Lazy public API: ``tavi.load_policy(run_dir)`` imports the learner only when used."""
    if name == "load_policy":
        from .learner.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'tavi' has no attribute {name!r}")


__all__ = ["ENV_IDS", "__version__", "load_policy"]
