"""``lola certs``: the CA and role certificates that the multi-host router's mutual TLS and access
control rely on."""

from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

import pytest

from deploy import certs, cli

OPENSSL = certs.find_openssl()


def _text(cert: Path) -> str:
    return subprocess.run(
        [OPENSSL, "x509", "-in", str(cert), "-noout", "-text"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout


def _verifies(ca: Path, cert: Path) -> bool:
    r = subprocess.run(
        [OPENSSL, "verify", "-CAfile", str(ca), str(cert)], capture_output=True, text=True
    )
    return r.returncode == 0


def test_each_role_gets_a_certificate_of_the_ca_named_by_its_role(tmp_path: Path) -> None:
    result = certs.generate(
        tmp_path, ("router", "perception", "controller"), router_names=("robot.local", "10.0.0.5")
    )
    assert result.ca_created
    for role, rc in result.roles.items():
        # what the access control's cert_common_names match
        assert certs.common_name(rc.cert) == role
        assert _verifies(result.ca_cert, rc.cert)
        assert stat.S_IMODE(os.stat(rc.key).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(result.ca_key).st_mode) == 0o600
    router = _text(result.roles["router"].cert)
    assert "DNS:robot.local" in router and "IP Address:10.0.0.5" in router
    assert "TLS Web Server Authentication" in router
    client = _text(result.roles["perception"].cert)
    assert (
        "TLS Web Client Authentication" in client and "TLS Web Server Authentication" not in client
    )
    assert "CA:FALSE" in client
    # a certificate of another CA does not verify against this one
    other = certs.generate(tmp_path / "other", ("perception",))
    assert not _verifies(result.ca_cert, other.roles["perception"].cert)


def test_an_existing_ca_is_reused_for_later_roles(tmp_path: Path) -> None:
    first = certs.generate(tmp_path, ("router",))
    ca_bytes = first.ca_cert.read_bytes()
    second = certs.generate(tmp_path, ("recorder",))
    assert not second.ca_created and second.ca_cert.read_bytes() == ca_bytes
    assert _verifies(second.ca_cert, second.roles["recorder"].cert)
    assert _verifies(second.ca_cert, first.roles["router"].cert)
    # the CA key kept elsewhere (as advised): refuse rather than replace the CA every host trusts
    first.ca_key.rename(tmp_path / "ca.key.away")
    with pytest.raises(certs.CertError, match="ca.pem exists without ca.key"):
        certs.generate(tmp_path, ("planner",))
    assert first.ca_cert.read_bytes() == ca_bytes and not (tmp_path / "planner.pem").exists()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"roles": ("Planner",)}, "role must be"),
        ({"roles": ("a/CN=x",)}, "role must be"),
        ({"roles": ("planner", "planner")}, "distinct"),
        ({"roles": ()}, "non-empty"),
        ({"roles": "planner"}, "non-empty list"),
        ({"roles": ("router",), "router_names": ("robot local",)}, "host name or an IP"),
        ({"roles": ("router",), "router_names": ("x,DNS:evil",)}, "host name or an IP"),
        ({"roles": ("router",), "router_names": ()}, "at least one router name"),
        ({"roles": ("planner",), "days": 0}, "days"),
    ],
)
def test_bad_requests_are_refused_before_any_file_is_written(
    tmp_path: Path, kwargs: dict, words: str
) -> None:
    target = tmp_path / "certs"
    with pytest.raises(certs.CertError, match=words):
        certs.generate(target, **kwargs)
    assert not target.exists()


def test_a_missing_openssl_is_named_with_its_remedy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(certs.CertError, match="openssl.*not found.*install"):
        certs.generate(tmp_path, ("planner",), openssl=str(tmp_path / "no-openssl"))
    monkeypatch.setattr(certs.shutil, "which", lambda name: None)
    monkeypatch.setattr(certs, "_FALLBACK_OPENSSL", str(tmp_path / "no-openssl"))
    with pytest.raises(
        certs.CertError, match="'openssl' command was not found.*apt-get install openssl"
    ):
        certs.generate(tmp_path, ("planner",))
    assert not (tmp_path / "ca.pem").exists()


def test_lola_certs_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "group"
    assert (
        cli.main(["certs", str(d), "--roles", "router", "perception", "--router-name", "10.0.0.5"])
        == 0
    )
    out = capsys.readouterr().out
    assert "new CA" in out and "perception" in out
    assert sorted(p.name for p in d.iterdir()) == [
        "ca.key",
        "ca.pem",
        "perception.key",
        "perception.pem",
        "router.key",
        "router.pem",
    ]
    assert "IP Address:10.0.0.5" in _text(d / "router.pem")
    assert cli.main(["certs", str(d), "--roles", "Bad!"]) == 2
    assert "role must be" in capsys.readouterr().err  # errors go to stderr
