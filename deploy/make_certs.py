"""Create the Dask cluster's TLS files: a private CA and one certificate it signs.

    python deploy/make_certs.py DIR [--host NAME ...] [--days 365]

writes ``DIR/ca.pem``, ``DIR/cert.pem`` and ``DIR/key.pem`` (0600) unless they exist. The
scheduler, the workers and the api all present ``cert.pem`` and trust only ``ca.pem``, so a
peer without a certificate from this CA cannot join the cluster or submit work to it (see
``deploy/README.md``, "Network boundary"). ``--host`` adds DNS names to the certificate
(``scheduler`` in compose, ``technomap-scheduler`` in Kubernetes). Needs ``cryptography``
(``pip install technomap[tls]``). The tests use :func:`make_certs` for loopback clusters.
"""
from __future__ import annotations

import argparse
import datetime
import ipaddress
from pathlib import Path


def make_certs(folder: Path, name: str = "technomap", hosts: tuple = (), days: int = 365) -> dict:
    """Write ``ca.pem``, ``cert.pem`` and ``key.pem`` into ``folder`` (names: localhost, 127.0.0.1, ``hosts``)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{name} CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=days))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"), *map(x509.DNSName, hosts),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem = serialization.Encoding.PEM
    (folder / "key.pem").touch(mode=0o600)
    (folder / "ca.pem").write_bytes(ca.public_bytes(pem))
    (folder / "cert.pem").write_bytes(cert.public_bytes(pem))
    (folder / "key.pem").write_bytes(key.private_bytes(pem, serialization.PrivateFormat.PKCS8,
                                                       serialization.NoEncryption()))
    (folder / "key.pem").chmod(0o600)
    return {"ca": str(folder / "ca.pem"), "cert": str(folder / "cert.pem"), "key": str(folder / "key.pem")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir", type=Path)
    p.add_argument("--host", action="append", default=[], help="DNS name of the scheduler (repeatable)")
    p.add_argument("--days", type=int, default=365)
    args = p.parse_args(argv)
    if all((args.dir / f).is_file() for f in ("ca.pem", "cert.pem", "key.pem")):
        print(f"{args.dir}: TLS files exist; keeping them")
        return 0
    make_certs(args.dir, hosts=tuple(args.host), days=args.days)
    print(f"{args.dir}: wrote ca.pem, cert.pem, key.pem")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
