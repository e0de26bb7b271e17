"""log.npz's stored zip (fleet.stored_zip): what numpy.save writes in each member, CRCs any reader checks."""

from __future__ import annotations

import io
import zipfile
import zlib

import numpy as np
import pytest

from fleet.stored_zip import write_npz


def arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    wide = rng.normal(size=(500, 9))
    return {"t": np.arange(500) * 1e-3, "z": rng.normal(size=(500, 3, 2)), "empty": np.zeros((0, 3, 2)),
            "strided": wide[:, 3:9].reshape(500, 3, 2),  # a run's columns of a stacked log: not contiguous
            "flags": rng.random(7) > 0.5, "meta": np.array('{"vehicles": ["heli1"], "status": "completed"}')}


def written(tmp_path, content=None):
    path = tmp_path / "log.npz"
    with open(path, "wb") as file:
        write_npz(file, content or arrays())
    return path


def test_numpy_load_reads_every_array_back(tmp_path):
    expected = arrays()
    with np.load(written(tmp_path)) as data:
        assert sorted(data.files) == sorted(expected)
        for name, a in expected.items():
            assert data[name].dtype == a.dtype and data[name].shape == a.shape and np.array_equal(data[name], a)


def test_each_member_is_what_numpy_save_writes_and_its_crc_is_the_zip_s(tmp_path):
    with zipfile.ZipFile(written(tmp_path)) as archive:
        assert archive.testzip() is None  # every CRC checked
        for name, a in arrays().items():
            saved = io.BytesIO()
            np.save(saved, a, allow_pickle=False)
            info = archive.getinfo(f"{name}.npy")
            assert archive.read(info) == saved.getvalue()
            assert info.CRC == zlib.crc32(saved.getvalue()) and info.compress_type == zipfile.ZIP_STORED


def test_a_corrupted_byte_is_caught_by_the_crc(tmp_path):
    path = written(tmp_path, {"x": np.ones((1000, 4))})
    raw = bytearray(path.read_bytes())
    raw[200] ^= 0x01  # inside x's data
    path.write_bytes(bytes(raw))
    with pytest.raises(zipfile.BadZipFile, match="CRC"):
        np.load(path)["x"]


def test_a_name_that_is_not_ascii_is_refused(tmp_path):
    with open(tmp_path / "x.npz", "wb") as file, pytest.raises(UnicodeEncodeError):
        write_npz(file, {"höhe": np.zeros(3)})
