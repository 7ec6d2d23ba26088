"""Export to the LeRobot dataset v3.0 layout and read it back."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tavi.bench.preprocess import synthetic_demo
from tavi.cli import main
from tavi.data import save_demo
from tavi.data.demo import DemoFormatError
from tavi.data.lerobot import export_lerobot, read_lerobot
from tavi.data.preprocess import PreprocessConfig, align_demo, load_aligned, preprocess

DATA = "data/chunk-000/file-000.parquet"
VIDEO = "videos/observation.images.front/chunk-000/file-000.mp4"


@pytest.fixture(scope="module")
def demos_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    for k, dur in enumerate((4.0, 3.0)):
        save_demo(synthetic_demo(duration_s=dur, image_size=32, seed=k), root / f"demo_{k}.h5")
    return root


def test_export_layout_and_lossless_read_back(demos_dir, tmp_path):
    preprocess(demos_dir, tmp_path / "aligned.h5")
    aligned = load_aligned(tmp_path / "aligned.h5")
    res = export_lerobot(tmp_path / "aligned.h5", tmp_path / "ds")
    root = tmp_path / "ds"
    assert res["episodes"] == 2 and res["frames"] == sum(len(d) for d in aligned)
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
                DATA, VIDEO):
        assert (root / rel).is_file(), rel
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 2 and info["total_frames"] == res["frames"] and info["total_tasks"] == 1
    feats = info["features"]
    assert feats["observation.tactile"] == {**feats["observation.tactile"], "dtype": "float32",
                                            "shape": [15, 4, 4, 3]}
    assert feats["observation.tactile"]["info"]["units"] == "N"
    assert feats["observation.images.front"]["dtype"] == "video"
    assert feats["observation.images.front"]["shape"] == [32, 32, 3]
    assert feats["observation.state"]["shape"] == [23] and len(feats["observation.state"]["names"]) == 23
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index", "action"):
        assert key in feats
    # plain pyarrow sees LeRobot's conventions: fixed-size lists for vectors, nested lists for the tactile array
    table = pq.read_table(root / DATA)
    assert pa.types.is_fixed_size_list(table.schema.field("observation.state").type)
    assert pa.types.is_list(table.schema.field("observation.tactile").type)
    np.testing.assert_allclose(table.column("timestamp").to_numpy(), np.concatenate(
        [np.arange(len(d)) / 10.0 for d in aligned]), atol=1e-6)
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert episodes["length"] == [len(d) for d in aligned]
    assert episodes["dataset_to_index"][0] == episodes["dataset_from_index"][1] == len(aligned[0])
    stats = json.loads((root / "meta/stats.json").read_text())
    assert np.array(stats["observation.tactile"]["max"]).shape == (15, 4, 4, 3)

    back = read_lerobot(root)
    assert [b.name for b in back] == [d.name for d in aligned]
    for a, b in zip(aligned, back):
        for key in ("timestamps", "grid_index", "hand_joints", "arm_pose", "fingertips", "tactile", "action"):
            va, vb = getattr(a, key), getattr(b, key)
            assert va.dtype == vb.dtype, key
            np.testing.assert_array_equal(vb, va, err_msg=key)  # bit-exact
        assert (b.task, b.source, b.tactile_units, b.grid_length) == (a.task, a.source, a.tactile_units,
                                                                      a.grid_length)
        assert b.indices.keys() == a.indices.keys()
        assert b.image.shape == a.image.shape
        assert np.abs(b.image.astype(int) - a.image).mean() < 6  # H.264 is lossy


def test_cli_export_from_demo_files(demos_dir, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "export", str(demos_dir), "--format", "lerobot", "--out", str(out), "--no-drop",
                 "--task", "flip the sponge", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    grid = preprocess(demos_dir, tmp_path / "a.h5", PreprocessConfig(drop_still=False))["grid_per_demo"]
    assert res["frames_per_episode"] == grid and grid["demo_0"] > grid["demo_1"] >= 30  # the whole 10 Hz grid
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    assert tasks == {"task_index": [0], "task": ["flip the sponge"]}
    assert main(["data", "validate", str(out)]) == 0
    assert "(lerobot): ok" in capsys.readouterr().out
    # an existing dataset is not overwritten unless asked
    assert main(["data", "export", str(demos_dir), "--format", "lerobot", "--out", str(out)]) == 2
    assert main(["data", "export", str(demos_dir), "--format", "lerobot", "--out", str(out), "--overwrite"]) == 0
    assert len(read_lerobot(out, decode_video=False)[0]) < grid["demo_0"]


def test_failed_export_leaves_nothing(tmp_path):
    a = align_demo(synthetic_demo(2.0, 16, 0), PreprocessConfig(), "a")
    b = align_demo(synthetic_demo(2.0, 16, 1), PreprocessConfig(), "b")
    b.tactile_units = "counts"
    with pytest.raises(ValueError, match="mix tactile units"):
        export_lerobot([a, b], tmp_path / "ds")
    c = align_demo(synthetic_demo(2.0, 15, 1), PreprocessConfig(), "c")  # odd frame size: H.264 refuses
    with pytest.raises(ValueError, match="even width and height"):
        export_lerobot([c], tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []


def test_reading_broken_datasets(tmp_path):
    a = align_demo(synthetic_demo(2.0, 16, 0), PreprocessConfig(), "a")
    export_lerobot([a], tmp_path / "ds")
    info_path = tmp_path / "ds/meta/info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(DemoFormatError, match=r"info.json: field 'codebase_version' is 'v2.1'"):
        read_lerobot(tmp_path / "ds")
    info_path.write_text(json.dumps(info))
    table = pq.read_table(tmp_path / "ds" / DATA)
    flat = pa.array(np.zeros(len(a) * 15 * 16 * 3, np.float32))
    wrong = pa.FixedSizeListArray.from_arrays(pa.FixedSizeListArray.from_arrays(flat, 3), 15 * 16)
    i = table.column_names.index("observation.tactile")
    pq.write_table(table.set_column(i, "observation.tactile", wrong), tmp_path / "ds" / DATA)
    with pytest.raises(DemoFormatError, match=r"file-000.parquet: column 'observation.tactile' has type"):
        read_lerobot(tmp_path / "ds")
    (tmp_path / "ds" / DATA).write_bytes(b"PAR1 truncated")
    with pytest.raises(DemoFormatError, match="not a readable parquet file"):
        read_lerobot(tmp_path / "ds")
    info_path.unlink()
    with pytest.raises(DemoFormatError, match="info.json: missing"):
        read_lerobot(tmp_path / "ds")
