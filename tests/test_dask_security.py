"""The Dask engines are authenticated: the local cluster speaks TLS with credentials made for it
alone (another local process cannot join it or run code in its workers, with no credentials or
with credentials of its own), and a shared scheduler is reached with the lab's CA, certificate and
key, checked with clear errors. Real LocalClusters, real client processes."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest
from certs import make_pki

from fleet.cli import main
from fleet.config import ConfigError
from fleet.sweep.engines import Pool, tls_security

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"

#: another local process trying to run code on the cluster at argv[1] (with no or its own credentials)
INTRUDER = """
import sys
from distributed import Client
from distributed.security import Security
for security in (None, Security.temporary()):
    for address in (sys.argv[1], sys.argv[1].replace("tls://", "tcp://")):
        try:
            with Client(address, timeout=5, security=security) as client:
                print("JOINED", client.submit(lambda: "ran in a worker").result(timeout=5), flush=True)
        except Exception as exc:
            print("REFUSED", type(exc).__name__, flush=True)
"""


def intrude(address: str) -> list[str]:
    done = subprocess.run([sys.executable, "-c", INTRUDER, address], capture_output=True, text=True, timeout=120)
    return [line for line in done.stdout.splitlines() if line.startswith(("JOINED", "REFUSED"))]


@pytest.mark.slow
def test_another_process_cannot_join_the_local_cluster():
    with Pool({}, str(ELEVATION), engine="local", workers=1) as pool:
        address = pool.client.scheduler.address
        assert address.startswith("tls://127.0.0.1:"), address
        tries = intrude(address)
        assert pool.client.submit(sum, [1, 2]).result(timeout=30) == 3  # the engine itself still works
    assert len(tries) == 4 and all(t.startswith("REFUSED") for t in tries), tries


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki"), router="scheduler", clients=("tuner",))


@pytest.mark.slow
def test_a_shared_tls_scheduler_is_reached_with_the_labs_credentials(pki):
    from distributed import LocalCluster
    from distributed.security import Security

    lab = Security(tls_ca_file=str(pki.ca), tls_scheduler_cert=str(pki.cert("scheduler")),
                   tls_scheduler_key=str(pki.key("scheduler")), tls_worker_cert=str(pki.cert("scheduler")),
                   tls_worker_key=str(pki.key("scheduler")), tls_client_cert=str(pki.cert("scheduler")),
                   tls_client_key=str(pki.key("scheduler")), require_encryption=True)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR, security=lab, protocol="tls://") as cluster:
        address = cluster.scheduler_address
        security = tls_security(pki.ca, pki.cert("tuner"), pki.key("tuner"))
        with Pool({}, str(ELEVATION), engine="dask", scheduler=address, security=security) as pool:
            assert pool.client.submit(sum, [2, 3]).result(timeout=30) == 5
        tries = intrude(address)
    assert tries and all(t.startswith("REFUSED") for t in tries), tries


def test_tls_credentials_are_checked_with_clear_errors(pki, tmp_path):
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate")
    with pytest.raises(ConfigError, match=r"--tls-ca .*missing.pem: no such file"):
        tls_security(tmp_path / "missing.pem", pki.cert("tuner"), pki.key("tuner"))
    with pytest.raises(ConfigError, match=r"--tls-ca .*junk.pem: not a CA certificate in PEM"):
        tls_security(junk, pki.cert("tuner"), pki.key("tuner"))
    with pytest.raises(ConfigError, match=r"--tls-cert .* --tls-key .*: not a certificate and its private key"):
        tls_security(pki.ca, pki.cert("tuner"), pki.key("scheduler"))  # a key of another certificate
    with pytest.raises(ConfigError, match="a TLS scheduler needs --tls-ca"):
        Pool({}, str(ELEVATION), engine="dask", scheduler="tls://127.0.0.1:1")
    with pytest.raises(ConfigError, match="need a tls:// scheduler address"):
        Pool({}, str(ELEVATION), engine="dask", scheduler="tcp://127.0.0.1:1",
             security=tls_security(pki.ca, pki.cert("tuner"), pki.key("tuner")))


def test_the_command_line_takes_the_credentials_together(tmp_path, capsys, pki):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("parameters:\n  m: {target: params.m_h, values: [1.0]}\n")
    args = ["sweep", str(ELEVATION), "--over", str(sweep), "--out", str(tmp_path / "out"),
            "--scheduler", "tls://127.0.0.1:1", "--quiet"]
    assert main(args + ["--tls-ca", str(pki.ca)]) == 2
    assert "--tls-ca, --tls-cert and --tls-key go together" in capsys.readouterr().err
    assert main(args + ["--tls-ca", str(tmp_path / "nope.pem"), "--tls-cert", str(pki.cert("tuner")),
                        "--tls-key", str(pki.key("tuner"))]) == 2
    assert "nope.pem: no such file" in capsys.readouterr().err
