"""Shared test setup: make ``tavi`` importable from ``src`` and keep every test hermetic.

The environment variables must be set before MuJoCo is first imported (``tavi._mujoco`` imports it), so they are
set at import time of this conftest, which pytest loads before any test module.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

# --- rendering and shader cache: headless EGL, Mesa's shader cache in a throw-away directory -----------------------
_MESA_CACHE = tempfile.mkdtemp(prefix="tavi-tests-mesa-")
atexit.register(shutil.rmtree, _MESA_CACHE, ignore_errors=True)
os.environ["MUJOCO_GL"] = "egl"
os.environ["PYOPENGL_PLATFORM"] = "egl"
os.environ["MESA_SHADER_CACHE_DIR"] = _MESA_CACHE
os.environ["MESA_SHADER_CACHE_DISABLE"] = "true"

assert "mujoco" not in sys.modules, "mujoco was imported before tests/conftest.py could configure rendering"

# --- src layout: use the installed package if there is one, else the working tree -----------------------------------
try:
    import tavi  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    import tavi  # noqa: F401

import pytest  # noqa: E402



@pytest.fixture(autouse=True)
def _run_in_tmp_path(tmp_path, monkeypatch):
    """MuJoCo writes MUJOCO_LOG.TXT into the working directory on warnings: keep that inside a temp dir."""
    monkeypatch.chdir(tmp_path)
    yield


@pytest.fixture(scope="module")
def image_encoder(tmp_path_factory):
    """A small untrained image encoder file (84 px, 16-d features) for training-run tests."""
    import torch

    from tavi.encoders.encoder import Encoder, save_encoder

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("enc") / "image.pt"
    save_encoder(Encoder({"modality": "image", "backbone": "small_cnn", "image_size": 84, "out_dim": 16}), path)
    return str(path)
