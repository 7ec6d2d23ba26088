"""Bad tavi-demo files: each gives a clear error naming the file and the field; conversions leave nothing."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from tavi.bench.preprocess import synthetic_demo
from tavi.cli import main
from tavi.data import load_demo, save_demo
from tavi.data.demo import DemoFormatError, demo_problems


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "demo.h5"
    return save_demo(synthetic_demo(duration_s=2.0, image_size=16), path)


def _copy(good, tmp_path):
    path = tmp_path / "demo.h5"
    path.write_bytes(good.read_bytes())
    return path


def _replace(path, key, fn):
    with h5py.File(path, "a") as f:
        data = fn(f[key][()])
        attrs = dict(f[key].attrs)
        del f[key]
        f.create_dataset(key, data=data)
        f[key].attrs.update(attrs)


def _nan_at(v, row):
    v = v.copy()
    v[row] = np.nan
    return v


def _attr(key, value):
    def set_attr(path):
        with h5py.File(path, "a") as f:
            obj, name = (f, key) if "/" not in key else (f[key.rsplit("/", 1)[0]], key.rsplit("/", 1)[1])
            obj.attrs[name] = value
    return set_attr


def _delete(key):
    def delete(path):
        with h5py.File(path, "a") as f:
            del f[key]
    return delete


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


BAD = {
    "truncated file": (_truncate, "not a readable HDF5 file, truncated or corrupt"),
    "not HDF5": (lambda p: p.write_bytes(b"this is not an HDF5 file" * 100), "not a readable HDF5 file"),
    "NaN in tactile": (lambda p: _replace(p, "streams/tactile/data", lambda v: _nan_at(v, 17)),
                       "streams/tactile/data contains NaN or infinite values (1 samples, first at sample 17)"),
    "inf in hand joints": (lambda p: _replace(p, "streams/hand_joints/data", lambda v: v + np.where(v > 1.1, np.inf,
                                                                                                  0)),
                           "streams/hand_joints/data contains NaN or infinite"),
    "NaN timestamp": (lambda p: _replace(p, "streams/arm_pose/timestamps", lambda v: _nan_at(v, 3)),
                      "streams/arm_pose/timestamps contains NaN or infinite values (first at sample 3)"),
    "non-monotonic timestamps": (lambda p: _replace(p, "streams/image/timestamps", lambda v: v[::-1]),
                                 "streams/image/timestamps must be strictly increasing (non-monotonic)"),
    "duplicated timestamps": (lambda p: _replace(p, "streams/tactile/timestamps",
                                                 lambda v: np.where(np.arange(len(v)) == 9, v[8], v)),
                              "streams/tactile/timestamps must be strictly increasing (duplicated): sample 9"),
    "missing stream": (_delete("streams/tactile"), "missing stream 'tactile'"),
    "missing timestamps": (_delete("streams/hand_joints/timestamps"), "streams/hand_joints has no 'timestamps'"),
    "timestamps length": (lambda p: _replace(p, "streams/hand_joints/timestamps", lambda v: v[:-2]),
                          "streams/hand_joints/timestamps has shape (599,), expected (601,)"),
    "wrong sample shape": (lambda p: _replace(p, "streams/tactile/data", lambda v: v.reshape(len(v), 15, 16, 3)),
                           "streams/tactile/data has shape (201, 15, 16, 3), expected (N, 15, 4, 4, 3)"),
    "wrong dtype": (lambda p: _replace(p, "streams/image/data", lambda v: v.astype(np.float32)),
                    "streams/image/data has dtype float32, expected kind 'u'"),
    "empty stream": (lambda p: (_replace(p, "streams/arm_pose/data", lambda v: v[:0]),
                                _replace(p, "streams/arm_pose/timestamps", lambda v: v[:0])),
                     "streams/arm_pose is empty (no samples)"),
    "unknown format version": (_attr("format_version", 99), "attribute 'format_version' is 99"),
    "wrong format": (_attr("format", "something-else"), "attribute 'format' is 'something-else'"),
    "corrupt metadata": (_attr("metadata", "{not json"), "attribute 'metadata' is not valid JSON"),
    "missing actions": (_delete("actions"), "missing group 'actions'"),
    "NaN in actions": (lambda p: _replace(p, "actions/data", lambda v: _nan_at(v, 4)),
                       "actions/data contains NaN or infinite"),
    "unknown tactile units": (_attr("streams/tactile/units", "volts"),
                              "streams/tactile attribute 'units' is 'volts', expected one of N, counts"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_demo_files(good, tmp_path, case, capsys):
    breaker, message = BAD[case]
    path = _copy(good, tmp_path)
    breaker(path)
    with pytest.raises(DemoFormatError) as e:
        load_demo(path)
    assert str(path) in str(e.value) and message in str(e.value), str(e.value)
    # validate lists it and exits non-zero
    assert main(["data", "validate", str(path)]) == 1
    out = capsys.readouterr().out
    assert message in out
    # preprocessing refuses it: exit 2, "error: ...", nothing left on disk
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["data", "preprocess", str(path), "--out", str(out_dir / "aligned.h5")]) == 2
    assert message in capsys.readouterr().err
    assert list(out_dir.iterdir()) == []


def test_validate_lists_all_problems_at_once(good, tmp_path, capsys):
    path = _copy(good, tmp_path)
    _replace(path, "streams/tactile/data", lambda v: _nan_at(v, 0))
    _replace(path, "streams/image/timestamps", lambda v: v[::-1])
    _delete("streams/arm_pose")(path)
    problems = demo_problems(path)
    assert len(problems) == 3
    assert main(["data", "validate", str(path), "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "demo" and len(res["problems"]) == 3
    assert all(str(path) in p for p in res["problems"])


def test_streams_without_overlap_fail_validation(good, tmp_path, capsys):
    path = _copy(good, tmp_path)
    _replace(path, "streams/image/timestamps", lambda v: v + 100.0)
    assert main(["data", "validate", str(path)]) == 1
    assert "streams do not overlap in time" in capsys.readouterr().out


def test_directory_without_demos(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["data", "preprocess", str(tmp_path / "empty"), "--out", str(tmp_path / "o.h5")]) == 2
    assert "contains no demonstration files" in capsys.readouterr().err
    assert main(["data", "validate", str(tmp_path / "empty")]) == 1


def test_preprocess_api_never_overwrites_silently(good, tmp_path):
    """The Python API keeps the CLI's promises: never onto an input, an existing output only with overwrite."""
    from tavi.data.preprocess import load_aligned, preprocess
    from tavi.io import InputError

    path = _copy(good, tmp_path)
    with pytest.raises(InputError, match="is the input"):
        preprocess(path, path, overwrite=True)
    out = tmp_path / "aligned.h5"
    out.write_bytes(b"an older result")
    with pytest.raises(InputError, match="exists"):
        preprocess(path, out)
    assert out.read_bytes() == b"an older result"
    preprocess(path, out, overwrite=True)
    assert len(load_aligned(out)) == 1


@pytest.mark.parametrize("key", ["hand_joints", "action", "tactile"])
def test_export_api_refuses_aligned_demos_with_nan(good, tmp_path, key):
    from tavi.data.lerobot import export_lerobot
    from tavi.data.preprocess import align_file

    demo = align_file(good)
    getattr(demo, key)[1] = np.nan
    with pytest.raises(DemoFormatError, match=f"demos/demo/{key} contains NaN"):
        export_lerobot([demo], tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
