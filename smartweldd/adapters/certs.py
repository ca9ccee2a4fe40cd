"""Certificates for the Zenoh API: a private CA and one certificate per identity, made with ``openssl``.

``smartweldd certs DIR --daemon-host cellpc.local --operator op1 --viewer hmi-hall`` writes ``ca.pem``,
``ca.key`` and ``<name>.pem`` / ``<name>.key`` for each identity. The common name (CN) of a certificate is the
identity the access-control rules name (``zenoh.access.operators = ["op1"]``). The exact openssl lines are in
docs/security.md; this module runs the same ones, so what the docs say is what the tests exercise.

EC P-256 keys in PKCS#8 (what Zenoh's rustls reads), X.509 v3 with a subjectAltName: rustls checks the
daemon's name against the SAN only, never the CN, so the daemon's certificate lists every name and address
HMIs use to reach it (localhost and 127.0.0.1 are always included).
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from smartweldd.errors import BadInputError, SmartweldError

CA_NAME = "ca"
CA_CN = "smartweldd-ca"
DAEMON_CN = "smartweldd-daemon"


class CertError(SmartweldError):
    """openssl is missing or failed."""


@dataclass(frozen=True)
class Identity:
    """One certificate to make: its common name and, for a listener, the names it is reached by."""

    cn: str
    hosts: tuple[str, ...] = ()


def _openssl(args: list[str], cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("openssl is not installed (apt-get install openssl)")
    proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {proc.stderr.strip().splitlines()[-1:]}")


def _check_cn(cn: str) -> str:
    if not cn or any(c in cn for c in "/\\=,+:\"' \t\n") or cn in (".", "..") or cn == CA_NAME:
        raise BadInputError(f"identity {cn!r} must be one word of letters, digits, '-', '_' or '.' "
                            f"(and not {CA_NAME!r})")
    return cn


def san(hosts: tuple[str, ...]) -> str:
    """``subjectAltName=DNS:localhost,IP:127.0.0.1,...`` for the given host names and addresses."""
    entries = ["DNS:localhost", "IP:127.0.0.1"]
    for h in hosts:
        try:
            entry = f"IP:{ipaddress.ip_address(h)}"
        except ValueError:
            entry = f"DNS:{h}"
        if entry not in entries:
            entries.append(entry)
    return "subjectAltName=" + ",".join(entries)


def make_ca(out: Path, *, days: int = 3650) -> tuple[Path, Path]:
    """``ca.pem`` and ``ca.key`` in ``out`` (kept if they exist: re-running adds identities to the same CA)."""
    out.mkdir(parents=True, exist_ok=True)
    pem, key = out / f"{CA_NAME}.pem", out / f"{CA_NAME}.key"
    if pem.exists() and key.exists():
        return pem, key
    _openssl(["req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
              "-keyout", key.name, "-out", pem.name, "-days", str(days), "-subj", f"/CN={CA_CN}",
              "-addext", "basicConstraints=critical,CA:TRUE",
              "-addext", "keyUsage=critical,keyCertSign,cRLSign"], out)
    os.chmod(key, 0o600)
    return pem, key


def make_cert(out: Path, ident: Identity, *, days: int = 825) -> tuple[Path, Path]:
    """``<cn>.pem`` and ``<cn>.key`` signed by the CA in ``out``; usable as server and as client."""
    cn = _check_cn(ident.cn)
    ca_pem, ca_key = make_ca(out)
    pem, key, csr, ext = (out / f"{cn}.pem", out / f"{cn}.key", out / f"{cn}.csr", out / f"{cn}.ext")
    _openssl(["req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
              "-keyout", key.name, "-out", csr.name, "-subj", f"/CN={cn}"], out)
    ext.write_text(f"{san(ident.hosts)}\nbasicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                   "extendedKeyUsage=serverAuth,clientAuth\n", encoding="utf-8")
    try:
        _openssl(["x509", "-req", "-in", csr.name, "-CA", ca_pem.name, "-CAkey", ca_key.name,
                  "-CAcreateserial", "-out", pem.name, "-days", str(days), "-extfile", ext.name], out)
    finally:
        csr.unlink(missing_ok=True)
        ext.unlink(missing_ok=True)
    os.chmod(key, 0o600)
    return pem, key


def make_set(out: Path, identities: list[Identity]) -> list[Path]:
    """The CA and every identity's certificate; returns the certificate paths. Every name is checked
    before anything is written."""
    for i in identities:
        _check_cn(i.cn)
    make_ca(out)
    return [make_cert(out, i)[0] for i in identities]
