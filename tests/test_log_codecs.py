"""log.npz's codecs (``outputs.log_compression``): stored members by default (written at the speed of the
disk), deflated or Zstandard on request; every one read back bit for bit by the bounded reader, the first
two by ``numpy.load`` too; a Zstandard member is bounded by the size its frame declares, before a byte
is decompressed."""

from __future__ import annotations

import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.config import ConfigError
from fleet.experiment import resolve_experiment
from fleet.output import LOG_CODECS, write_log
from fleet.runlog import MAX_LOG_BYTES, LogFileError, RunLog, read_log_arrays

ROOT = Path(__file__).resolve().parents[1]


def experiment(tmp_path: Path, **outputs):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = 0.2
    doc["outputs"] = {"figures": False, **outputs}
    return resolve_experiment(doc, tmp_path / "x.yaml")


def a_log(exp, T: int = 200) -> RunLog:
    """A log of ``exp``'s shape with noise in it (NaN padding included, as mixed fleets have)."""
    rng = np.random.default_rng(1)
    N, p = exp.N, exp.vehicles[0].vtype.p
    n, m = max(v.vtype.n for v in exp.vehicles), max(v.vtype.m for v in exp.vehicles)
    x = rng.normal(size=(T, N, n))
    x[:, 0, -1] = np.nan
    return RunLog(t=np.arange(T) * exp.control_period, r=rng.normal(size=(T, len(exp.channels))),
                  z=rng.normal(size=(T, N, p)), c=rng.normal(size=(T, N, p)), x=x, u=rng.normal(size=(T, N, m)),
                  xi=rng.normal(size=(T, N, p)))


@pytest.mark.parametrize("codec", LOG_CODECS)
def test_every_codec_reads_back_bit_for_bit(tmp_path, codec):
    exp = experiment(tmp_path, log_compression=codec)
    log = a_log(exp)
    path = write_log(tmp_path / "log.npz", exp, "serial", log)
    arrays, meta = read_log_arrays(path)
    for name in ("t", "r", "z", "c", "x", "u", "xi"):
        np.testing.assert_array_equal(arrays[name], getattr(log, name))
    assert meta["vehicles"] == [v.id for v in exp.vehicles]
    with zipfile.ZipFile(path) as archive:
        methods = {info.compress_type for info in archive.infolist()}
    assert methods == {zipfile.ZIP_DEFLATED if codec == "zlib" else zipfile.ZIP_STORED}
    if codec != "zstd":  # numpy.load reads the others (the documented readers of each)
        with np.load(path) as npz:
            np.testing.assert_array_equal(npz["x"], log.x)


def test_the_default_log_is_stored_not_compressed(tmp_path):
    exp = experiment(tmp_path)
    assert exp.outputs.log_compression == "none"
    path = write_log(tmp_path / "log.npz", exp, "serial", a_log(exp))
    with zipfile.ZipFile(path) as archive:
        assert {info.compress_type for info in archive.infolist()} == {zipfile.ZIP_STORED}


def test_an_unknown_codec_is_a_config_error_naming_the_key(tmp_path):
    with pytest.raises(ConfigError, match="log_compression"):
        experiment(tmp_path, log_compression="lz4")


def zstd_log(tmp_path: Path, member: str, frame: bytes) -> Path:
    """A zstd log of a real run whose ``member`` is replaced by ``frame``."""
    exp = experiment(tmp_path, log_compression="zstd")
    path = write_log(tmp_path / "log.npz", exp, "serial", a_log(exp))
    with zipfile.ZipFile(path) as archive:
        parts = {info.filename: archive.read(info) for info in archive.infolist()}
    parts[f"{member}.npy.zst"] = frame
    crafted = tmp_path / "crafted.npz"
    with zipfile.ZipFile(crafted, "w") as archive:
        for name, data in parts.items():
            archive.writestr(name, data)
    return crafted


def test_a_zstd_frame_that_declares_too_much_is_refused_from_its_header(tmp_path):
    # magic, frame header descriptor (8-byte content size, no single segment), window descriptor, the size;
    # no block follows: the reader must refuse before it decompresses anything
    frame = b"\x28\xb5\x2f\xfd" + bytes([0b11000000, 0x58]) + struct.pack("<Q", 2 * MAX_LOG_BYTES)
    with pytest.raises(LogFileError, match="decompressed"):
        read_log_arrays(zstd_log(tmp_path, "x", frame))


def test_a_zstd_frame_without_its_size_is_refused(tmp_path):
    import zstandard

    frame = zstandard.ZstdCompressor(write_content_size=False).compress(b"\x93NUMPY" + bytes(100))
    with pytest.raises(LogFileError, match="does not declare its size"):
        read_log_arrays(zstd_log(tmp_path, "u", frame))


def test_a_damaged_zstd_member_is_a_log_file_error(tmp_path):
    import zstandard

    good = zstandard.ZstdCompressor(write_content_size=True).compress(bytes(4096))
    with pytest.raises(LogFileError, match="damaged|not a"):
        read_log_arrays(zstd_log(tmp_path, "z", good[:12] + b"\xff" * (len(good) - 12)))
