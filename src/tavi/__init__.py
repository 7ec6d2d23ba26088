"""TAVI: tactile dexterity from visual incentives (Guzey et al., "See to Touch").

The package is laid out along the paper's pipeline:

- :mod:`tavi.robot`   the simulated Allegro hand on a Cartesian wrist, with 15 tactile pads and a camera;
- :mod:`tavi.tasks`   the paper's tasks: objects, placements, success tests, scripted experts;
- :mod:`tavi.envs`    the Gymnasium environment composing robot and task;
- :mod:`tavi.data`    the demonstration format and recording;
- :mod:`tavi.evaluation` policies run at fixed or random placements, success rates, videos.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    """Lazy public API: ``tavi.load_policy(run_dir)`` imports the learner only when used."""
    if name == "load_policy":
        from .learner.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'tavi' has no attribute {name!r}")
