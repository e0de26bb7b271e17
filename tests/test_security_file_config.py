"""The lab security file goes through the typed-configuration mechanism, before anything runs."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
import yaml

from fleet.bus.security import SecurityConfigError, security_from_mapping
from fleet.commands.schema import schema

ROOT = Path(__file__).resolve().parents[1]


def test_the_generated_schema_agrees_with_the_model():
    v = jsonschema.Draft202012Validator(schema("security"))
    good = {"identity": {"user": "controller", "password_file": "secrets/c.pass"}, "users_file": "users.txt",
            "tls": {"ca": "ca.pem", "cert": "c.pem", "key": "c.key", "mutual": True},
            "acl": {"controllers": ["controller"], "fleets": ["lab"], "rigs": {"heli1": ["rig1"]},
                    "readers": {"monitors": ["screen"], "needs": {"heli1": ["heli2"]}}}}
    assert not list(v.iter_errors(good))
    for bad in ({"acl": {"controllers": ["c"], "colour": 1}}, {"tls": {"ca": "ca.pem", "mutual": "yes"}},
                {"identity": {"user": "c"}}, {"acl": {"controllers": ["c"], "fleets": []}}):
        assert list(v.iter_errors(bad)), bad
        with pytest.raises(SecurityConfigError, match=r"^security file .*sec\.yaml: (acl|tls|identity)"):
            security_from_mapping(bad, "sec.yaml")


def test_fleet_run_refuses_a_bad_security_file_before_the_design(tmp_path):
    sec = tmp_path / "lab.yaml"
    sec.write_text(yaml.safe_dump({"acl": {"controllers": ["controller"], "rigs": {"heli1": []}},
                                   "users_file": "users.txt"}))
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "fleet", "run", str(ROOT / "experiments/liu2006_elevation_step.yaml"),
                           "--backend", "bus", "--security", str(sec), "--out", str(tmp_path / "out"), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"fleet run: error: security file {sec}: acl.rigs.heli1: name at least one rig identity"
    assert not (tmp_path / "out" / "bus").exists()  # nothing was started
    assert time.monotonic() - t0 < 60
