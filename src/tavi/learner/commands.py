"""The typed command lines of ``tavi train`` and ``tavi run``: dataclasses parsed by tyro (imported by the CLI only
when one of them runs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import tyro

from ..io import InputError
from .config import TrainConfig


@dataclass
class TrainCommand:
    """``tavi train``: online training (a residual learner on open-loop replay, OT reward) into a run directory.

    Attributes:
        train: the training settings (defaults: :class:`tavi.learner.config.TrainConfig`).
        out: run directory (config.json, checkpoint.pt, policy.pt, videos, tensorboard).
        resume: continue the run in ``out`` with its own settings (``--steps`` extends its budget).
        overwrite: replace the run in ``out``.
        progress: a progress bar.
    """

    out: str
    train: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=TrainConfig)
    resume: bool = False
    overwrite: bool = False
    progress: bool = True


def tyro_parse(cls, argv: list[str], prog: str, default=None):
    """Parse with tyro (``--help`` prints the settings and exits 0); a bad option or value, and a setting's own check
    (e.g. drqv2.nstep must be >= 1), raise InputError with one line."""
    import contextlib
    import io
    import re

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cls, args=argv, prog=prog, default=default)
    except SystemExit as e:
        if not e.code:
            raise
        text = re.sub(r"[\u2500-\u257f]", " ", captured.getvalue())  # tyro's box drawing
        text = text.split("For full helptext")[0]
        lines = [" ".join(line.split()) for line in text.splitlines() if line.strip() and set(line.strip()) != {"-"}]
        body = []
        for line in lines[1:]:  # after the title, up to tyro's hints
            if line.startswith(("Argument helptext", "Perhaps you meant", "Similar arguments")):
                break
            body.append(line)
        raise InputError(f"{prog}: " + " ".join(body or lines)) from None
    except ValueError as e:  # a setting's own check
        raise InputError(str(e)) from None


def check_sections(cfg: TrainConfig, defaults: TrainConfig | None = None) -> None:
    """A setting of a learner not in use is an error (it would be silently ignored)."""
    from .learners import LEARNER_SECTIONS

    defaults = defaults or TrainConfig()
    for section in ("drqv2", "held_offset", "touch_offset"):
        if section not in LEARNER_SECTIONS[cfg.learner] and getattr(cfg, section) != getattr(defaults, section):
            changed = [k for k, v in getattr(cfg, section).to_dict().items()
                       if v != getattr(getattr(defaults, section), k)]
            flag = f"--{section.replace('_', '-')}.{changed[0].replace('_', '-')}"
            raise InputError(f"{flag}: a {section} setting, but the learner is {cfg.learner}")
