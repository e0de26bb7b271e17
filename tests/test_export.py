"""``fleet export``: every format read back with its own reader gives the arrays of log.npz."""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_folder(tmp_path: Path, experiment: str = "liu2006_elevation_step", duration: float = 0.5,
               backend: dict | None = None) -> Path:
    """A finished run folder of a short run of a shipped experiment (``fleet run``)."""
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / f"{experiment}.yaml").read_text()))
    doc["name"] = f"export-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["run"] = {**doc.get("run", {}), "duration": duration}
    doc["outputs"] = {"figures": False}
    if backend:
        doc["backend"] = backend
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    return out


def npz(out: Path) -> dict:
    with np.load(out / "log.npz") as data:
        return {k: data[k] for k in data.files}


def mcap_arrays(path: Path) -> dict[str, dict[str, list]]:
    """{topic: {field: values in tick order}} of an MCAP file, with the schemas checked."""
    from mcap.reader import make_reader

    topics: dict[str, dict[str, list]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            fields = json.loads(schema.data)["properties"]
            body = json.loads(message.data)
            assert set(body) == set(fields), channel.topic
            cols = topics.setdefault(channel.topic, {})
            for k, v in body.items():
                cols.setdefault(k, []).append(np.nan if v is None else v)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    topics["helilab"] = json.loads(meta["helilab"]["meta"])
    return topics


def check_mcap(out: Path, log: dict) -> None:
    meta = json.loads(str(log["meta"]))
    topics = mcap_arrays(main_export(out, "mcap"))
    assert topics["helilab"]["vehicles"] == ["heli1", "heli2", "heli3"]
    np.testing.assert_array_equal(topics["/reference"]["t"], log["t"])
    np.testing.assert_array_equal(topics["/reference"]["tick"], np.arange(log["t"].size))
    for j, name in enumerate(meta["outputs"]):
        np.testing.assert_array_equal(topics["/reference"][name], log["r"][:, j])
    for i, vid in enumerate(meta["vehicles"]):
        for array, labels in (("z", meta["outputs"]), ("c", meta["outputs"]), ("xi", meta["outputs"]),
                              ("x", meta["states"][i]), ("u", meta["inputs"][i])):
            got = np.stack([topics[f"/{vid}/{array}"][label] for label in labels], axis=1)
            np.testing.assert_array_equal(got, log[array][:, i, : len(labels)])


def check_mat(out: Path, log: dict) -> None:
    from scipy.io import loadmat

    mat = loadmat(main_export(out, "mat"))
    np.testing.assert_array_equal(mat["t"].ravel(), log["t"])
    assert mat["t"].shape == (log["t"].size, 1)
    for name in ("r", "z", "c", "x", "u", "xi"):
        assert mat[name].shape == log[name].shape, name
        np.testing.assert_array_equal(mat[name], log[name])
    units = mat["units"][0, 0]
    assert units["t"][0] == "s"
    assert [str(u[0]) for u in units["x"][0]] == ["rad"] * 3 + ["rad/s"] * 3
    assert [str(u[0]) for u in units["u"][1]] == ["V", "V"]
    assert [str(v[0]) for v in mat["labels"][0, 0]["vehicles"][0]] == ["heli1", "heli2", "heli3"]
    assert json.loads(str(mat["meta"][0]))["strategy"] == json.loads(str(log["meta"]))["strategy"]


def check_tables(out: Path, log: dict) -> None:
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    meta = json.loads(str(log["meta"]))
    parquet = pq.read_table(main_export(out, "parquet"))
    csv = pacsv.read_csv(main_export(out, "csv"))
    assert parquet.num_rows == csv.num_rows == log["t"].size
    assert parquet.schema.field("heli2.x.elevation").metadata[b"unit"] == b"rad"
    assert json.loads(parquet.schema.metadata[b"helilab"])["vehicles"] == meta["vehicles"]
    for table, name in ((parquet, lambda n, u: n), (csv, lambda n, u: f"{n} [{u}]")):
        np.testing.assert_array_equal(table[name("t", "s")].to_numpy(), log["t"])
        np.testing.assert_array_equal(table[name("r.elevation", "rad")].to_numpy(), log["r"][:, 0])
        for i, vid in enumerate(meta["vehicles"]):
            for j, (label, unit) in enumerate(zip(meta["states"][i], meta["state_units"][i])):
                np.testing.assert_array_equal(table[name(f"{vid}.x.{label}", unit)].to_numpy(), log["x"][:, i, j])
            np.testing.assert_array_equal(table[name(f"{vid}.u.V_b", "V")].to_numpy(), log["u"][:, i, 1])
            np.testing.assert_array_equal(table[name(f"{vid}.xi.travel", "rad")].to_numpy(), log["xi"][:, i, 1])


def main_export(out: Path, fmt: str) -> Path:
    target = out / f"exported.{fmt}"
    assert main(["export", str(out), "--format", fmt, "--out", str(target), "--quiet"]) == 0
    assert target.is_file() and not target.with_name(target.name + ".part").exists()
    return target


def test_simulation_run_round_trips_through_every_format(tmp_path):
    out = run_folder(tmp_path)
    log = npz(out)
    check_mcap(out, log)
    check_mat(out, log)
    check_tables(out, log)
    # the default file name sits next to the log
    assert main(["export", str(out), "--format", "csv", "--quiet"]) == 0 and (out / "log.csv").is_file()


@pytest.mark.slow
def test_bus_run_round_trips_with_its_timing(tmp_path):
    from mcap.reader import make_reader
    from scipy.io import loadmat

    out = run_folder(tmp_path, duration=0.3, backend={"type": "bus", "mode": "lockstep"})
    log = npz(out)
    check_mcap(out, log)
    check_mat(out, log)
    check_tables(out, log)
    mat = loadmat(out / "exported.mat")
    T = log["t"].size
    assert mat["latency"].shape == (T, 3) and np.all(mat["latency"] > 0) and np.all(mat["miss"] == 0)
    with open(out / "exported.mcap", "rb") as f:
        timing = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages(topics=["/heli2/timing"])]
    assert len(timing) == T and timing[5]["latency"] == mat["latency"][5, 1]
    run_json = json.loads((out / "bus" / "run.json").read_text())
    with open(out / "exported.mcap", "rb") as f:
        first = next(iter(make_reader(f).iter_messages()))[2]
    assert abs(first.log_time * 1e-9 - run_json["started"]) < 1e-3


def test_a_folder_without_a_log_is_a_clear_error(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "mat"]) == 2
    err = capsys.readouterr().err
    assert "no log.npz" in err and str(tmp_path) in err and "Traceback" not in err


def test_mixed_fleet_columns_use_each_vehicles_own_names_and_units(tmp_path):
    """A tandem3dof leader with vstand_yaw followers: NaN padding stays in .mat, tables drop it."""
    import pyarrow.parquet as pq
    from scipy.io import loadmat

    out = run_folder(tmp_path, "mixed_fleet_elevation", duration=0.2)
    log = npz(out)
    table = pq.read_table(main_export(out, "parquet"))
    assert table.schema.field("stand1.z.altitude").metadata[b"unit"] == b"m"
    assert table.schema.field("heli.z.elevation").metadata[b"unit"] == b"rad"
    assert "stand1.x.pitch" not in table.column_names and "heli.x.pitch" in table.column_names
    np.testing.assert_array_equal(table["stand1.c.yaw"].to_numpy(), log["c"][:, 1, 1])
    np.testing.assert_array_equal(table["stand2.x.altitude_rate"].to_numpy(), log["x"][:, 2, 2])
    mat = loadmat(main_export(out, "mat"))
    np.testing.assert_array_equal(mat["x"], log["x"])  # NaN padding where it is in log.npz
    assert np.isnan(mat["x"][:, 1, 4:]).all()
    assert [str(u[0]) if u.size else "" for u in mat["units"][0, 0]["z"][1]] == ["m", "rad"]
    check_mcap_topics = mcap_arrays(main_export(out, "mcap"))
    np.testing.assert_array_equal(check_mcap_topics["/stand2/z"]["altitude"], log["z"][:, 2, 0])
