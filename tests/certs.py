"""Throwaway X.509 material for TLS tests: a CA, a router certificate, client certificates.

:func:`make_pki` writes PEM files into a directory: ``<ca>.pem``/``<ca>.key`` for the CA,
and for each leaf ``<name>.pem``/``<name>.key`` (PKCS#8 EC P-256 keys, which zenoh's rustls
reads). The router certificate carries the SANs ``DNS:localhost`` and ``IP:127.0.0.1`` (or
the addresses given as ``router_ips``; rustls checks the SAN, never the CN, against the name in ``tls/<host>:<port>``);
client certificates carry their name as the subject common name, which zenoh's ACL matches
as ``cert_common_names``. Uses the ``cryptography`` package when it is installed, else the
``openssl`` command line. Nothing touches the network.
"""

from __future__ import annotations

import datetime
import ipaddress
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Pki:
    """Paths of a generated CA and its leaves: ``pki.cert(name)``, ``pki.key(name)``."""

    directory: Path
    ca_name: str

    @property
    def ca(self) -> Path:
        return self.directory / f"{self.ca_name}.pem"

    def cert(self, name: str) -> Path:
        return self.directory / f"{name}.pem"

    def key(self, name: str) -> Path:
        return self.directory / f"{name}.key"


def make_pki(directory: str | Path, ca_name: str = "ca", router: str = "router",
             clients: tuple[str, ...] = ("controller", "intruder"), days: int = 2,
             backend: str | None = None, router_ips: tuple[str, ...] = ("127.0.0.1",)) -> Pki:
    """Generate a CA ``ca_name``, a router certificate (SANs ``localhost`` and ``router_ips``) and
    client certificates in ``directory``.

    ``backend`` is ``"cryptography"``, ``"openssl"`` or None (the first available).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    pki = Pki(directory, ca_name)
    backend = backend or ("cryptography" if _has_cryptography() else "openssl")
    make = {"cryptography": _make_with_cryptography, "openssl": _make_with_openssl}[backend]
    make(pki, router, clients, days, router_ips)
    return pki


def _has_cryptography() -> bool:
    try:
        import cryptography.x509  # noqa: F401
    except ImportError:
        return False
    return True


def _make_with_cryptography(pki: Pki, router: str, clients: tuple[str, ...], days: int,
                            router_ips: tuple[str, ...]) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC) - datetime.timedelta(minutes=5)

    def write_key(key, path: Path) -> None:
        path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
        path.chmod(0o600)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "helilab test"),
                          x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = (x509.CertificateBuilder()
               .subject_name(name(f"helilab test CA {pki.ca_name}")).issuer_name(name(f"helilab test CA {pki.ca_name}"))
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                            crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    pki.ca.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    write_key(ca_key, pki.key(pki.ca_name))

    def leaf(cn: str, server: bool) -> None:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (x509.CertificateBuilder()
                   .subject_name(name(cn)).issuer_name(ca_cert.subject)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days))
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False,
                                                key_encipherment=False, data_encipherment=False, key_agreement=False,
                                                key_cert_sign=False, crl_sign=False, encipher_only=False,
                                                decipher_only=False), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                   .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                                  critical=False))
        sans = ([x509.DNSName("localhost"), *(x509.IPAddress(ipaddress.ip_address(ip)) for ip in router_ips)]
                if server else [x509.DNSName(cn)])
        builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        pki.cert(cn).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        write_key(key, pki.key(cn))

    leaf(router, server=True)
    for client in clients:
        leaf(client, server=False)


def _make_with_openssl(pki: Pki, router: str, clients: tuple[str, ...], days: int,
                       router_ips: tuple[str, ...]) -> None:
    openssl = shutil.which("openssl")
    if openssl is None:
        raise RuntimeError("neither the 'cryptography' package nor the 'openssl' command is available")

    def run(*args: str) -> None:
        subprocess.run([openssl, *args], check=True, capture_output=True, timeout=30, cwd=pki.directory)

    def new_key(path: Path) -> None:
        run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path))
        path.chmod(0o600)

    ca_key = pki.key(pki.ca_name)
    new_key(ca_key)
    ext = pki.directory / f"{pki.ca_name}.ext"
    ext.write_text("[v3_ca]\nbasicConstraints=critical,CA:TRUE,pathlen:0\n"
                   "keyUsage=critical,digitalSignature,keyCertSign,cRLSign\nsubjectKeyIdentifier=hash\n")
    run("req", "-x509", "-new", "-key", str(ca_key), "-sha256", "-days", str(days),
        "-subj", f"/O=helilab test/CN=helilab test CA {pki.ca_name}", "-config", str(ext),
        "-extensions", "v3_ca", "-out", str(pki.ca))

    def leaf(cn: str, server: bool) -> None:
        key, csr, leaf_ext = pki.key(cn), pki.directory / f"{cn}.csr", pki.directory / f"{cn}.ext"
        new_key(key)
        run("req", "-new", "-key", str(key), "-subj", f"/O=helilab test/CN={cn}", "-out", str(csr))
        san = ",".join(["DNS:localhost", *(f"IP:{ip}" for ip in router_ips)]) if server else f"DNS:{cn}"
        leaf_ext.write_text("basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                            f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={san}\n"
                            "authorityKeyIdentifier=keyid\n")
        run("x509", "-req", "-in", str(csr), "-CA", str(pki.ca), "-CAkey", str(ca_key), "-CAcreateserial",
            "-sha256", "-days", str(days), "-extfile", str(leaf_ext), "-out", str(pki.cert(cn)))

    leaf(router, server=True)
    for client in clients:
        leaf(client, server=False)
