"""TAVI: tactile dexterity from visual incentives (Guzey et al., "See to Touch").

The package is laid out along the paper's pipeline:

- :mod:`tavi.robot`   the simulated Allegro hand on a Cartesian wrist, with 15 tactile pads and a camera;
- :mod:`tavi.tasks`   the paper's tasks: objects, placements, success tests, scripted experts;
- :mod:`tavi.envs`    the Gymnasium environment composing robot and task;
- :mod:`tavi.data`    the demonstration format and recording;
- :mod:`tavi.evaluation` policies run at fixed or random placements, success rates, videos.
"""

__version__ = "0.1.0"
