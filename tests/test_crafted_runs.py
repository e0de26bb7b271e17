"""Crafted run folders (zip bombs, pickled object arrays, truncated and empty members, odd meta,
hostile YAML and JSON beside the log) get one clear error naming the file from every reader
(``fleet export``, ``report``, ``identify``, ``replay``, ``dashboard DIR``), never a traceback, a
hang or a memory blow-up. The full matrix of commands runs in benchmarks/input_campaign.py."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
import yaml

import fleet

sys.path.insert(0, str(Path(__file__).parent))
from crafted_runs import FILE_CASES, NPZ_CASES, consistent_bomb, copy_run, craft, limited_run, members, write_npz  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: the tree whose fleet package is imported (subprocesses run the same code)
CODE = Path(fleet.__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def env(tmp: Path) -> dict:
    return {"PYTHONPATH": str(CODE), "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(tmp),
            "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(tmp / "numba"))}


@pytest.fixture(scope="module")
def real_run(tmp_path_factory) -> Path:
    """A short finished simulation run of three helicopters (2 s at 200 Hz, serial only)."""
    tmp = tmp_path_factory.mktemp("real")
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["run"].update(duration=2.0, control_rate=200)
    doc["design"]["strategies"] = ["serial"]
    doc["outputs"] = {"figures": False}
    (tmp / "short.yaml").write_text(yaml.safe_dump(doc))
    done = limited_run([sys.executable, "-m", "fleet.cli", "run", str(tmp / "short.yaml"), "--out", str(tmp / "run"),
                        "--quiet"], tmp, env(tmp), timeout=300)
    assert done.code == 0, done.stderr
    return tmp / "run"


def readers():
    """(name, function of a folder) of every shared reader a command goes through."""
    from fleet.commands.report import load_run
    from fleet.dashboard.log_view import log_view
    from fleet.export import export
    from fleet.identify.fit import load_record

    return {"export mcap": lambda d: export(d, "mcap", d / "out.mcap", progress=False),
            "export csv": lambda d: export(d, "csv", d / "out.csv", progress=False),
            "report": lambda d: load_run(d),
            "identify": lambda d: load_record(d, "heli2"),
            "dashboard": lambda d: log_view(d)}


@pytest.mark.parametrize("case", sorted(NPZ_CASES) + sorted(FILE_CASES))
def test_a_crafted_folder_reads_or_fails_with_one_typed_error_naming_the_file(real_run, tmp_path, case):
    from fleet.config import ConfigError

    folder = craft(real_run, tmp_path / "run", case)
    for name, read in readers().items():
        try:
            read(folder)
        except ConfigError as exc:  # RunFolderError, DamagedRun, IdentificationError: typed user errors
            text = str(exc)
            assert "\n" not in text, f"{name}: {text!r}"
            assert str(folder) in text, f"{name}: the message does not name the file: {text}"
        except Exception as exc:  # noqa: BLE001 - anything else is the bug this test is about
            pytest.fail(f"{case}: {name} raised {type(exc).__name__}: {exc}")


def test_every_shared_reader_error_is_typed():
    """The readers' own errors are ConfigError (one line, exit 2) rather than bare ValueError."""
    from fleet.commands.report import DamagedRun
    from fleet.config import ConfigError
    from fleet.identify.fit import IdentificationError
    from fleet.runfolder import RunFolderError
    from fleet.runlog import LogFileError

    for error in (DamagedRun, IdentificationError, RunFolderError, LogFileError):
        assert issubclass(error, ConfigError), error


def test_the_log_limit_is_the_run_limit():
    from fleet.experiment import MAX_RUN_BYTES
    from fleet.runlog import MAX_LOG_BYTES

    assert MAX_LOG_BYTES == MAX_RUN_BYTES


@pytest.fixture(scope="module")
def zip_bomb(real_run, tmp_path_factory) -> Path:
    """A 1.5 MB log.npz whose x member decompresses to 1.5 GiB (the other members are the real ones)."""
    folder = copy_run(real_run, tmp_path_factory.mktemp("bomb") / "run")
    write_npz(folder / "log.npz", members(real_run / "log.npz"), {"x.npy": (int(1.5 * 1024**3 / 8 / 54), 3, 18)})
    return folder


@pytest.mark.parametrize("command", [["export", "{}", "--format", "mcap", "--quiet"], ["report", "{}", "--quiet"],
                                     ["identify", "{}", "--vehicle", "heli1", "--params", "m_h", "--quiet"],
                                     ["dashboard", "{}", "--listen", "127.0.0.1:{port}"],
                                     ["replay", "{}", "--quiet", "--connect", "tcp/127.0.0.1:9"]],
                         ids=lambda c: c[0])
def test_a_zip_bomb_is_refused_from_its_headers(zip_bomb, tmp_path, command):
    from fleet.bus.session import free_tcp_port

    argv = [sys.executable, "-m", "fleet.cli", *[a.format(zip_bomb, port=free_tcp_port()) for a in command]]
    done = limited_run(argv, tmp_path, env(tmp_path), timeout=60, address_space=4 * 1024**3)
    assert done.code in (1, 2) and not done.traceback, done.stderr[-3000:]
    assert f"{zip_bomb}/log.npz" in done.stderr and "limit is 1,024 MiB" in done.stderr, done.stderr[-3000:]
    assert done.rss < 400 * 1024**2, f"peak {done.rss / 1024**2:.0f} MiB"


@pytest.mark.slow
def test_a_log_at_the_limit_exports_in_bounded_memory(real_run, tmp_path):
    """A valid log of 512 MiB (tiny on disk): Parquet and CSV export in blocks, within 2 GiB."""
    folder = consistent_bomb(real_run, tmp_path / "big", 512 * 1024**2)
    for fmt in ("parquet", "csv"):
        argv = [sys.executable, "-m", "fleet.cli", "export", str(folder), "--format", fmt, "--quiet"]
        done = limited_run(argv, tmp_path, env(tmp_path), timeout=120, address_space=8 * 1024**3)
        assert done.code == 0, done.stderr[-3000:]
        assert done.rss < 2 * 1024**3 * 0.5, f"{fmt}: peak {done.rss / 1024**2:.0f} MiB for a 512 MiB log"
