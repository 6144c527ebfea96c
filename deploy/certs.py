"""``lola certs DIR``: a certificate authority and one TLS certificate per role, for a multi-host
group.

    lola certs DIR [--roles ROLE ...] [--router-name NAME ...] [--days N]

Why: over a network, the group's zenoh router (``rt_core.zenoh_config.secure_router_config``)
accepts only clients that present a certificate signed by the group's CA (mutual TLS), and its
access-control rules name the roles by the certificate's common name (CN). So each host needs
the CA certificate, and its own role's certificate and key; nothing else.

Files written in DIR (keys are mode 0600):

- ``ca.pem``, ``ca.key``: the CA. An existing pair is reused, so that a later
  ``lola certs DIR --roles NEWROLE`` adds a certificate the router already trusts. ``ca.key`` is
  only needed to sign: keep it off the robot's hosts.
- ``<role>.pem``, ``<role>.key`` for every role (default: the group's roles and ``router``):
  CN = the role. The router's certificate is a TLS server certificate whose subjectAltNames are
  the ``--router-name`` values (host names and IP addresses the clients dial; default
  ``localhost`` and ``127.0.0.1``), because clients verify the router's name. The others are
  client certificates.

Keys are ECDSA P-256 (fast to make, accepted by zenoh's rustls); certificates are signed with
SHA-256. The work is done by the ``openssl`` command (no Python dependency): it must be on PATH
or at ``/usr/bin/openssl``.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import re
import secrets
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

#: the role whose certificate is the router's (TLS server) certificate
ROUTER_ROLE = "router"
#: default roles: every long-lived process of the group (rt_core.zenoh_config.GROUP_ROLES) and the
#: router
DEFAULT_ROLES: tuple[str, ...] = (
    "router",
    "launcher",
    "controller",
    "planner",
    "simhost",
    "perception",
    "recorder",
)
#: default names of the router in its certificate (what a client on the router's own host dials)
DEFAULT_ROUTER_NAMES: tuple[str, ...] = ("localhost", "127.0.0.1")
CA_DAYS = 3650  #: validity of a new CA
DEFAULT_DAYS = 825  #: validity of a role certificate
CA_COMMON_NAME = "lola-rca group CA"

_ROLE_RE = re.compile(r"[a-z0-9_\-]{1,64}")
_DNS_RE = re.compile(
    r"(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)*"
)
_FALLBACK_OPENSSL = "/usr/bin/openssl"


class CertError(RuntimeError):
    """Certificates could not be made: openssl missing or failing, a bad role or name."""


@dataclass(frozen=True)
class RoleCert:
    """Where one role's certificate and key are."""

    role: str
    cert: Path
    key: Path


@dataclass(frozen=True)
class CertSet:
    """The result of ``generate``: the CA files and each role's files."""

    directory: Path
    ca_cert: Path
    ca_key: Path
    ca_created: bool
    roles: dict[str, RoleCert]


def find_openssl() -> str:
    """The openssl executable; CertError naming the remedy when there is none."""
    path = shutil.which("openssl") or (
        _FALLBACK_OPENSSL if os.access(_FALLBACK_OPENSSL, os.X_OK) else None
    )
    if path is None:
        raise CertError(
            "the 'openssl' command was not found (PATH or /usr/bin/openssl); "
            "install it, e.g. 'apt-get install openssl', and run again"
        )
    return path


def _run(openssl: str, args: Sequence[str]) -> None:
    try:
        subprocess.run([openssl, *args], check=True, capture_output=True, text=True, timeout=60)
    except subprocess.CalledProcessError as exc:
        raise CertError(
            f"openssl {args[0]} failed (exit {exc.returncode}): {exc.stderr.strip()[-2000:]}"
        ) from None
    except subprocess.TimeoutExpired:
        raise CertError(f"openssl {args[0]} did not finish within 60 s") from None


def _check_role(role: str) -> None:
    if not isinstance(role, str) or not _ROLE_RE.fullmatch(role):
        raise CertError(
            "role must be 1-64 characters of [a-z0-9_-] (it "
            f"becomes the certificate's CN), got {role!r}"
        )


def _san_entry(name: str) -> str:
    """``IP:...`` or ``DNS:...`` for one router name; CertError for anything else
    (no injection into openssl)."""
    try:
        return f"IP:{ipaddress.ip_address(name)}"
    except ValueError:
        pass
    if isinstance(name, str) and _DNS_RE.fullmatch(name):
        return f"DNS:{name}"
    raise CertError(f"router name must be a host name or an IP address, got {name!r}")


def _new_key(openssl: str, key: Path) -> None:
    """An ECDSA P-256 private key (PKCS#8 PEM), created with mode 0600 before a byte is written."""
    fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.close(fd)
    os.chmod(key, 0o600)
    _run(
        openssl,
        ["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(key)],
    )
    os.chmod(key, 0o600)


def _make_ca(openssl: str, cert: Path, key: Path) -> None:
    _new_key(openssl, key)
    _run(
        openssl,
        [
            "req",
            "-x509",
            "-new",
            "-key",
            str(key),
            "-sha256",
            "-days",
            str(CA_DAYS),
            "-subj",
            f"/CN={CA_COMMON_NAME}",
            "-out",
            str(cert),
            "-addext",
            "basicConstraints=critical,CA:TRUE,pathlen:0",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
            "-addext",
            "subjectKeyIdentifier=hash",
        ],
    )


def _make_role(
    openssl: str,
    directory: Path,
    ca_cert: Path,
    ca_key: Path,
    role: str,
    router_names: Sequence[str],
    days: int,
) -> RoleCert:
    cert, key = directory / f"{role}.pem", directory / f"{role}.key"
    _new_key(openssl, key)
    if role == ROUTER_ROLE:
        usage = "serverAuth,clientAuth"
        san = ",".join(_san_entry(n) for n in router_names)
    else:
        usage = "clientAuth"
        san = f"DNS:{role}"
    ext = (
        "basicConstraints=critical,CA:FALSE\n"
        "keyUsage=critical,digitalSignature\n"
        f"extendedKeyUsage={usage}\n"
        f"subjectAltName={san}\n"
        "subjectKeyIdentifier=hash\n"
        "authorityKeyIdentifier=keyid\n"
    )
    with tempfile.TemporaryDirectory(prefix="lola-certs-") as tmp:
        csr, extfile = Path(tmp) / "req.csr", Path(tmp) / "ext.cnf"
        extfile.write_text(ext)
        _run(openssl, ["req", "-new", "-key", str(key), "-subj", f"/CN={role}", "-out", str(csr)])
        _run(
            openssl,
            [
                "x509",
                "-req",
                "-in",
                str(csr),
                "-CA",
                str(ca_cert),
                "-CAkey",
                str(ca_key),
                "-set_serial",
                f"0x{secrets.token_hex(16)}",
                "-sha256",
                "-days",
                str(days),
                "-extfile",
                str(extfile),
                "-out",
                str(cert),
            ],
        )
    return RoleCert(role, cert, key)


def generate(
    directory: str | os.PathLike[str],
    roles: Sequence[str] = DEFAULT_ROLES,
    *,
    router_names: Sequence[str] = DEFAULT_ROUTER_NAMES,
    days: int = DEFAULT_DAYS,
    openssl: str | None = None,
) -> CertSet:
    """Make (or reuse) the CA in ``directory`` and issue a fresh certificate and key for each role.

    Everything is checked before openssl runs, so that a bad role or name leaves no half-made
    files. ``openssl`` overrides the executable (tests use it to simulate a missing one).
    """
    if isinstance(roles, str) or not roles:
        raise CertError(f"roles must be a non-empty list of role names, got {roles!r}")
    for r in roles:
        _check_role(r)
    if len(set(roles)) != len(roles):
        raise CertError(f"roles must be distinct, got {list(roles)}")
    if ROUTER_ROLE in roles:
        if isinstance(router_names, str) or not router_names:
            raise CertError("the router certificate needs at least one router name (--router-name)")
        for n in router_names:
            _san_entry(n)
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= CA_DAYS:
        raise CertError(f"days must be an integer in 1..{CA_DAYS}, got {days!r}")
    if openssl is None:
        openssl = find_openssl()
    elif not (os.path.isfile(openssl) and os.access(openssl, os.X_OK)):
        raise CertError(
            f"the 'openssl' command was not found at {openssl!r}; "
            "install it, e.g. 'apt-get install openssl'"
        )

    d = Path(directory)
    ca_cert, ca_key = d / "ca.pem", d / "ca.key"
    if ca_cert.exists() != ca_key.exists():
        # a new CA here would silently replace the one every host trusts
        have, missing = (ca_cert, ca_key) if ca_cert.exists() else (ca_key, ca_cert)
        raise CertError(
            f"{have} exists without {missing.name}: put it back to sign with that CA, "
            "or use another directory for a new CA"
        )
    d.mkdir(parents=True, exist_ok=True)
    created = not ca_cert.exists()
    if created:
        _make_ca(openssl, ca_cert, ca_key)
    issued = {r: _make_role(openssl, d, ca_cert, ca_key, r, router_names, days) for r in roles}
    return CertSet(d, ca_cert, ca_key, created, issued)


def common_name(cert: str | os.PathLike[str], openssl: str | None = None) -> str:
    """The subject CN of a PEM certificate (what zenoh's access control matches)."""
    exe = openssl or find_openssl()
    out = subprocess.run(
        [exe, "x509", "-in", str(cert), "-noout", "-subject", "-nameopt", "multiline"],
        check=True,
        capture_output=True,
        text=True,
        timeout=30,
    ).stdout
    for line in out.splitlines():
        k, _, v = line.strip().partition("=")
        if k.strip() == "commonName":
            return v.strip()
    raise CertError(f"{cert}: no commonName in the subject")


# ------------------------------------------------------------------------------ the subcommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Make a CA and one TLS certificate per role for a multi-host group "
        "(mutual TLS to the zenoh router; its access control names roles by CN)."
    )
    parser.add_argument(
        "dir", type=Path, help="where to write ca.pem, ca.key, <role>.pem, <role>.key"
    )
    parser.add_argument(
        "--roles",
        nargs="+",
        default=list(DEFAULT_ROLES),
        metavar="ROLE",
        help=f"roles to issue certificates for (default: {' '.join(DEFAULT_ROLES)})",
    )
    parser.add_argument(
        "--router-name",
        action="append",
        default=None,
        metavar="NAME",
        help="host name or IP address clients use to reach the router; repeatable "
        f"(default: {' '.join(DEFAULT_ROUTER_NAMES)})",
    )
    parser.add_argument(
        "--days",
        type=int,
        default=DEFAULT_DAYS,
        help=f"validity of each role certificate (default {DEFAULT_DAYS})",
    )


def run(args: argparse.Namespace) -> int:
    try:
        result = generate(
            args.dir,
            args.roles,
            router_names=args.router_name or DEFAULT_ROUTER_NAMES,
            days=args.days,
        )
    except CertError as exc:
        print(f"lola certs: {exc}", file=sys.stderr)
        return 2
    print(
        f"{'new' if result.ca_created else 'existing'} CA: "
        f"{result.ca_cert} (keep {result.ca_key.name} off the robot's hosts)"
    )
    for rc in result.roles.values():
        print(f"  {rc.role}: {rc.cert} {rc.key}")
    print(
        "copy ca.pem and the host's own <role>.pem/.key to "
        "each host; see docs/channels.md, 'Multi-host security'"
    )
    return 0
