"""Looking at data (summary, gaps, figure) and the per-source tactile normalisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi.bench.preprocess import synthetic_demo
from tavi.cli import main
from tavi.data import save_demo
from tavi.data.demo import Stream
from tavi.data.inspection import stream_summary
from tavi.data.normalize import TactileNormalizer, fit_tactile_normalizer, tactile_normalizer, tactile_stats


def test_gaps_and_dropped_frames():
    ts = np.arange(100) / 30.0
    s = stream_summary(ts, 30.0)
    assert (s["samples"], s["gaps"], s["dropped"]) == (100, 0, 0)
    assert s["rate_hz"] == pytest.approx(30.0)
    gappy = np.delete(ts, [40, 41, 42, 43, 44, 70])  # 5 frames lost in one gap, 1 in another
    s = stream_summary(gappy, 30.0)
    assert (s["gaps"], s["dropped"]) == (2, 6)
    assert s["max_interval_s"] == pytest.approx(6 / 30.0)
    s = stream_summary(gappy)  # no nominal rate: the median interval is the period
    assert (s["gaps"], s["dropped"]) == (2, 6)


def test_inspect_cli_summary_and_figure(tmp_path, capsys):
    demo = synthetic_demo(duration_s=3.0, image_size=24)
    cam = demo.streams["image"]
    keep = np.ones(len(cam), bool)
    keep[20:24] = False  # the camera drops 4 frames
    demo.streams["image"] = Stream(cam.data[keep], cam.timestamps[keep], "rgb", "", 30.0)
    save_demo(demo, tmp_path / "d.h5")
    assert main(["data", "inspect", str(tmp_path / "d.h5"), "--json", "--figure-dir", str(tmp_path / "fig")]) == 0
    res = json.loads(capsys.readouterr().out)
    streams = res["streams"]
    assert streams["image"]["dropped"] == 4 and streams["image"]["gaps"] == 1
    assert streams["hand_joints"]["nominal_rate_hz"] == 300.0
    assert streams["hand_joints"]["rate_hz"] == pytest.approx(300.0, rel=0.01)
    assert streams["tactile"]["units"] == "N" and streams["tactile"]["shape"] == [15, 4, 4, 3]
    assert res["duration_s"] == pytest.approx(3.0, abs=0.002) and res["problems"] == []
    fig = tmp_path / "fig" / "d_inspect.png"
    assert res["figure"] == str(fig)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 20_000
    assert main(["data", "inspect", str(tmp_path / "d.h5"), "--no-figure"]) == 0
    text = capsys.readouterr().out
    assert "hand_joints" in text and "dropped" in text


def test_tactile_normalisation_per_source():
    counts = tactile_normalizer("counts")
    x = np.array([-2000.0, -1000.0, 0.0, 500.0, 1000.0, 3000.0], np.float32)
    # T-Dex's convention: clamp to +-1000, then (x + 1000) / 2000
    np.testing.assert_allclose(counts.to_unit_interval(x), (np.clip(x, -1000, 1000) + 1000) / 2000)
    newtons = tactile_normalizer("N")
    assert newtons(np.array([5.0, 20.0])).tolist() == [0.5, 1.0]
    with pytest.raises(ValueError, match="unknown tactile units"):
        tactile_normalizer("volts")

    rng = np.random.default_rng(0)
    t = np.zeros((50, 15, 4, 4, 3), np.float32)
    t[..., 2] = rng.uniform(0, 4.0, (50, 15, 4, 4))
    t += 100.0  # a drifting zero
    fitted = fit_tactile_normalizer(t, "counts", quantile=1.0, baseline_samples=5)
    assert np.abs(fitted(t)).max() == pytest.approx(1.0)
    again = TactileNormalizer.from_dict(json.loads(json.dumps(fitted.to_dict())))
    np.testing.assert_allclose(again(t), fitted(t))
    stats = tactile_stats(t, "counts")
    assert stats["count"] == 50 * 15 * 16 and len(stats["mean"]) == 3
