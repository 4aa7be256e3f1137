"""``goatd keys`` and goatd.keys: the CA and certificates for Zenoh mutual TLS, checked as X.509 (cryptography's
own path validation, the webpki-like rules rustls applies), as files (modes, no overwriting), through the command
line, and by zenoh itself accepting them on loopback (and refusing an expired or foreign one)."""

from __future__ import annotations

import grp
import ipaddress
import json
import os
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TypeVar

import pytest
import yaml
import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from cryptography.x509.verification import PolicyBuilder, Store, VerificationError

from goatd import keys
from goatd.keys import Credentials, KeysError

OPERATORS = ("alice", "bob_laptop")
HOSTS = ("localhost", "127.0.0.1", "::1", "Goat.Example")
DELIVERY_TIMEOUT_S = 5.0
REFUSAL_WAIT_S = 1.5
"""How long a refused operator is watched for a link that must never come: a handshake on loopback takes ms."""
pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def restrictive_umask() -> Iterator[None]:
    # 077 would turn a plain open's 0644 into 0600: the modes must come out exact whatever the caller's umask.
    previous = os.umask(0o077)
    yield
    os.umask(previous)


@pytest.fixture
def made(tmp_path: Path, restrictive_umask: None) -> dict[str, Credentials]:
    return keys.robot_and_operators(tmp_path / "keys", "r1", OPERATORS, hosts=HOSTS)


def load(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def common_name(certificate: x509.Certificate) -> str:
    return str(certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


E = TypeVar("E", bound=x509.ExtensionType)


def extension(certificate: x509.Certificate, kind: type[E]) -> x509.Extension[E]:
    return certificate.extensions.get_extension_for_class(kind)


# --- the files --------------------------------------------------------------------------------------------------


def test_the_set_is_one_directory_of_pem_files_with_exact_modes(made: dict[str, Credentials], tmp_path: Path) -> None:
    out = tmp_path / "keys"
    assert list(made) == ["robot", *OPERATORS]
    stems = ["ca", "robot", *OPERATORS]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{s}{suffix}" for s in stems for suffix in (".pem", ".key"))
    assert mode(out) == 0o700
    for stem in stems:
        assert mode(out / f"{stem}.key") == 0o600, stem
        assert mode(out / f"{stem}.pem") == 0o644, stem
        assert (out / f"{stem}.key").read_bytes().startswith(b"-----BEGIN PRIVATE KEY-----\n")  # PKCS#8
    for name, credentials in made.items():
        assert credentials.ca == out / "ca.pem"
        assert credentials.certificate == out / f"{name}.pem"
        assert credentials.private_key == out / f"{name}.key"


def test_each_key_is_the_p256_key_of_its_certificate(made: dict[str, Credentials]) -> None:
    for credentials in made.values():
        key = serialization.load_pem_private_key(credentials.private_key.read_bytes(), password=None)
        assert isinstance(key, ec.EllipticCurvePrivateKey) and isinstance(key.curve, ec.SECP256R1)
        spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        assert key.public_key().public_bytes(*spki) == load(credentials.certificate).public_key().public_bytes(*spki)


# --- what the certificates say ----------------------------------------------------------------------------------


def test_common_names_and_subject_alt_names(made: dict[str, Credentials]) -> None:
    robot = load(made["robot"].certificate)
    assert made["robot"].common_name == common_name(robot) == "robot-r1"
    san = extension(robot, x509.SubjectAlternativeName).value
    # Addresses as IP entries (webpki never matches an address against a DNS entry), names in lower case.
    assert san.get_values_for_type(x509.DNSName) == ["localhost", "goat.example"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("::1")]
    alice = load(made["alice"].certificate)
    assert made["alice"].common_name == common_name(alice) == "alice"
    assert extension(alice, x509.SubjectAlternativeName).value.get_values_for_type(x509.DNSName) == ["alice"]
    # An underscore makes no DNS name: the SAN webpki wants of every leaf is then a URI.
    bob = extension(load(made["bob_laptop"].certificate), x509.SubjectAlternativeName).value
    assert list(bob) == [x509.UniformResourceIdentifier("urn:goatd:bob_laptop")]


def test_the_ca_and_leaf_extensions_rustls_requires(made: dict[str, Credentials]) -> None:
    ca = load(made["robot"].ca)
    constraints = extension(ca, x509.BasicConstraints)
    assert constraints.critical and constraints.value.ca and constraints.value.path_length == 0
    usage = extension(ca, x509.KeyUsage)
    assert usage.critical and usage.value.key_cert_sign and usage.value.crl_sign and not usage.value.digital_signature
    ca_key_id = extension(ca, x509.SubjectKeyIdentifier).value.digest
    for credentials in made.values():
        leaf = load(credentials.certificate)
        assert leaf.issuer == ca.subject
        assert not extension(leaf, x509.BasicConstraints).value.ca
        leaf_usage = extension(leaf, x509.KeyUsage).value
        assert leaf_usage.digital_signature and not leaf_usage.key_cert_sign
        assert list(extension(leaf, x509.ExtendedKeyUsage).value) == [
            ExtendedKeyUsageOID.SERVER_AUTH,
            ExtendedKeyUsageOID.CLIENT_AUTH,
        ]
        assert extension(leaf, x509.AuthorityKeyIdentifier).value.key_identifier == ca_key_id
        key = serialization.load_pem_private_key(credentials.private_key.read_bytes(), password=None)
        assert isinstance(key, ec.EllipticCurvePrivateKey)
        assert extension(leaf, x509.SubjectKeyIdentifier).value == x509.SubjectKeyIdentifier.from_public_key(
            key.public_key()
        )


def test_validity_starts_a_little_before_now_and_lasts_the_days_asked(made: dict[str, Credentials]) -> None:
    now = datetime.now(UTC)
    for credentials, days in [(c, keys.LEAF_DAYS) for c in made.values()] + [(made["robot"], keys.CA_DAYS)]:
        certificate = load(credentials.ca if days == keys.CA_DAYS else credentials.certificate)
        assert now - timedelta(hours=2) < certificate.not_valid_before_utc < now
        assert abs(certificate.not_valid_after_utc - (now + timedelta(days=days))) < timedelta(minutes=5)


def test_every_leaf_verifies_against_its_ca_and_no_other(made: dict[str, Credentials], tmp_path: Path) -> None:
    ca = load(made["robot"].ca)
    for credentials in made.values():
        load(credentials.certificate).verify_directly_issued_by(ca)
    store = Store([ca])
    robot = load(made["robot"].certificate)
    for host in ("localhost", "goat.example", "127.0.0.1", "::1"):
        PolicyBuilder().store(store).build_server_verifier(keys.san_entry(host)).verify(robot, [])
    with pytest.raises(VerificationError):
        PolicyBuilder().store(store).build_server_verifier(x509.DNSName("other.example")).verify(robot, [])
    for name in OPERATORS:
        PolicyBuilder().store(store).build_client_verifier().verify(load(made[name].certificate), [])
    # Another CA of the same (default) name: the signature, not the name, tells them apart.
    other_ca, _ = keys.create_ca(tmp_path / "other")
    with pytest.raises(InvalidSignature):
        robot.verify_directly_issued_by(load(other_ca))
    with pytest.raises(VerificationError):
        PolicyBuilder().store(Store([load(other_ca)])).build_client_verifier().verify(
            load(made["alice"].certificate), []
        )


def test_an_expired_certificate_can_be_issued(made: dict[str, Credentials], tmp_path: Path) -> None:
    ca, ca_key = made["robot"].ca, made["robot"].ca.with_suffix(".key")
    ended = datetime.now(UTC) - timedelta(days=1)
    expired = keys.issue(tmp_path / "keys", ca, ca_key, "alice", file_stem="expired", not_after=ended)
    certificate = load(expired.certificate)
    assert certificate.not_valid_after_utc == ended.replace(microsecond=0)
    assert certificate.not_valid_before_utc == (ended - timedelta(days=keys.LEAF_DAYS)).replace(microsecond=0)
    certificate.verify_directly_issued_by(load(ca))
    with pytest.raises(VerificationError, match="not valid at validation time"):
        PolicyBuilder().store(Store([load(ca)])).build_client_verifier().verify(certificate, [])
    pinned = keys.issue(
        tmp_path / "keys",
        ca,
        ca_key,
        "alice",
        file_stem="pinned",
        not_before=datetime(2020, 1, 1, tzinfo=UTC),
        not_after=datetime(2020, 2, 1, tzinfo=UTC),
    )
    assert load(pinned.certificate).not_valid_after_utc == datetime(2020, 2, 1, tzinfo=UTC)


@pytest.mark.parametrize(
    ("not_before", "not_after", "message"),
    [
        (datetime(2020, 1, 1), None, "no time zone"),  # naive: local time or UTC? refused rather than guessed
        (datetime(2020, 2, 1, tzinfo=UTC), datetime(2020, 1, 1, tzinfo=UTC), "must come after"),
    ],
)
def test_a_validity_that_makes_no_sense_is_refused(
    made: dict[str, Credentials], tmp_path: Path, not_before: datetime, not_after: datetime | None, message: str
) -> None:
    ca = made["robot"].ca
    with pytest.raises(KeysError, match=message):
        keys.issue(tmp_path / "x", ca, ca.with_suffix(".key"), "carol", not_before=not_before, not_after=not_after)
    assert not (tmp_path / "x").exists()


# --- refusals ---------------------------------------------------------------------------------------------------


def test_nothing_is_overwritten_unless_asked(made: dict[str, Credentials], tmp_path: Path) -> None:
    out = tmp_path / "keys"
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(KeysError, match=r"refusing to overwrite .*ca\.pem"):
        keys.robot_and_operators(out, "r1", OPERATORS, hosts=HOSTS)
    with pytest.raises(KeysError, match=r"refusing to overwrite .*alice\.pem"):
        keys.issue(out, made["alice"].ca, out / "ca.key", "alice")
    with pytest.raises(KeysError, match=r"refusing to overwrite .*ca\.pem"):
        keys.create_ca(out)
    # A set that would overwrite only its last file writes none of the others first.
    with pytest.raises(KeysError, match=r"refusing to overwrite .*bob_laptop\.key"):
        keys.from_existing_ca(out, out, operators=["carol", "bob_laptop"])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before

    again = keys.robot_and_operators(out, "r1", OPERATORS, hosts=HOSTS, overwrite=True)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(after) == sorted(before)  # replaced in place: no temporary file left beside them
    assert all(after[name] != before[name] for name in before)
    assert mode(again["robot"].private_key) == 0o600 and mode(again["robot"].certificate) == 0o644


def test_the_ca_files_cannot_be_reused_as_a_leaf_stem(made: dict[str, Credentials], tmp_path: Path) -> None:
    with pytest.raises(KeysError, match="CA's own files"):
        keys.issue(tmp_path / "y", made["robot"].ca, made["robot"].ca.with_suffix(".key"), "ca", overwrite=True)


@pytest.mark.parametrize(
    "name", ["", "-x", ".hidden", "a/b", "../up", "a b", "x" * 65, "naïve", "tab\t", "ca", "robot", "robot-r1"]
)
def test_bad_operator_names_are_refused_before_anything_is_written(tmp_path: Path, name: str) -> None:
    with pytest.raises(KeysError, match="operator name"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["fine", name])
    assert not (tmp_path / "k").exists()


@pytest.mark.parametrize("robot_id", ["", "r.1", "r/1", "-r", "x" * 59])
def test_bad_robot_ids_are_refused(tmp_path: Path, robot_id: str) -> None:
    with pytest.raises(KeysError, match="robot id"):
        keys.robot_and_operators(tmp_path / "k", robot_id, ["operator"])
    assert not (tmp_path / "k").exists()


def test_the_longest_robot_id_still_makes_a_64_character_common_name(tmp_path: Path) -> None:
    made = keys.robot_and_operators(tmp_path / "k", "x" * 58, [])
    assert len(common_name(load(made["robot"].certificate))) == 64


def test_duplicate_operators_are_refused(tmp_path: Path) -> None:
    with pytest.raises(KeysError, match="must differ"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["alice", "alice"])


@pytest.mark.parametrize(
    "host",
    [
        "",
        "a..b",
        "-a.example",
        "a-.example",
        "a_b.example",
        "*.example",
        "goat.example.",
        "10.0.0.300",
        "10.1",
        "fe80::1%eth0",
        "[goat.example]",
        "x" * 64 + ".example",
        "ünï.example",
        "goat example",
        "tls/127.0.0.1:7447",
    ],
)
def test_bad_hosts_are_refused(tmp_path: Path, host: str) -> None:
    with pytest.raises(KeysError, match="host"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["operator"], hosts=("localhost", host))
    assert not (tmp_path / "k").exists()


@pytest.mark.parametrize(
    ("host", "entry"),
    [
        ("[::1]", x509.IPAddress(ipaddress.ip_address("::1"))),
        ("192.168.1.20", x509.IPAddress(ipaddress.ip_address("192.168.1.20"))),
        ("GOAT.local", x509.DNSName("goat.local")),
        ("xn--nxasmq6b.example", x509.DNSName("xn--nxasmq6b.example")),
        ("1goat", x509.DNSName("1goat")),
    ],
)
def test_hosts_parse_as_addresses_or_names(host: str, entry: x509.GeneralName) -> None:
    assert keys.san_entry(host) == entry


def test_the_robot_needs_a_host(tmp_path: Path) -> None:
    with pytest.raises(KeysError, match="at least one host"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["operator"], hosts=())


@pytest.mark.parametrize("days", [0, -1])
def test_days_must_be_at_least_one(tmp_path: Path, days: int) -> None:
    with pytest.raises(KeysError, match="days"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["operator"], days=days)
    assert not (tmp_path / "k").exists()


# --- sharing with the service's group ---------------------------------------------------------------------------

MISSING_GROUP = "goatd-test-no-such-group"


def test_a_missing_group_fails_clearly_before_writing(tmp_path: Path) -> None:
    with pytest.raises(KeyError):
        grp.getgrnam(MISSING_GROUP)
    with pytest.raises(KeysError, match=f"group '{MISSING_GROUP}' does not exist"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["operator"], group=MISSING_GROUP)
    assert not (tmp_path / "k").exists()


def test_the_group_may_read_the_robots_key_and_nothing_else_secret(tmp_path: Path, restrictive_umask: None) -> None:
    group = grp.getgrgid(os.getegid()).gr_name  # one this process may give files to, root or not
    gid = grp.getgrnam(group).gr_gid
    out = tmp_path / "k"
    made = keys.robot_and_operators(out, "r1", ["operator"], group=group)
    robot = made["robot"]
    assert mode(robot.private_key) == 0o640 and robot.private_key.stat().st_gid == gid
    for path in (robot.ca, robot.certificate):
        assert mode(path) == 0o644 and path.stat().st_gid == gid
    assert mode(out / "ca.key") == 0o600 and mode(made["operator"].private_key) == 0o600
    assert mode(out) == 0o710 and out.stat().st_gid == gid  # the group passes through, lists nothing
    assert out not in keys.unreachable_by_group(robot.private_key, group)


def test_a_group_this_user_is_not_in_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # As an ordinary user in no group but its own (the suite may run as root, who may give files to any group).
    monkeypatch.setattr(os, "geteuid", lambda: 4242)
    monkeypatch.setattr(os, "getegid", lambda: 4242)
    monkeypatch.setattr(os, "getgroups", lambda: [4242])
    group = grp.getgrgid(0).gr_name
    with pytest.raises(KeysError, match=f"cannot give files to group '{group}': this user is not in it"):
        keys.robot_and_operators(tmp_path / "k", "r1", ["operator"], group=group)
    assert not (tmp_path / "k").exists()


# --- more certificates from an existing CA -----------------------------------------------------------------------


def test_more_operators_and_a_renewed_robot_from_the_existing_ca(made: dict[str, Credentials], tmp_path: Path) -> None:
    ca_dir = tmp_path / "keys"
    more = keys.from_existing_ca(tmp_path / "laptop", ca_dir, operators=["carol"])
    assert list(more) == ["carol"]
    assert more["carol"].ca == tmp_path / "laptop" / "ca.pem"
    assert more["carol"].ca.read_bytes() == (ca_dir / "ca.pem").read_bytes()
    assert not (tmp_path / "laptop" / "ca.key").exists()
    load(more["carol"].certificate).verify_directly_issued_by(load(ca_dir / "ca.pem"))

    renewed = keys.from_existing_ca(ca_dir, ca_dir, robot_id="r1", hosts=("goat.local",), overwrite=True)
    assert renewed["robot"].ca == ca_dir / "ca.pem"
    robot = load(renewed["robot"].certificate)
    robot.verify_directly_issued_by(load(ca_dir / "ca.pem"))
    assert extension(robot, x509.SubjectAlternativeName).value.get_values_for_type(x509.DNSName) == ["goat.local"]


def test_a_ca_key_that_is_not_the_cas_is_refused(made: dict[str, Credentials], tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "ca.pem").write_bytes(made["robot"].ca.read_bytes())
    (mixed / "ca.key").write_bytes(made["alice"].private_key.read_bytes())
    with pytest.raises(KeysError, match="not the private key"):
        keys.from_existing_ca(tmp_path / "out", mixed, operators=["carol"])
    (mixed / "ca.pem").write_bytes(made["alice"].certificate.read_bytes())
    with pytest.raises(KeysError, match="not a CA"):
        keys.from_existing_ca(tmp_path / "out", mixed, operators=["carol"])
    assert not (tmp_path / "out").exists()


# --- the command line -------------------------------------------------------------------------------------------


def goatd_keys(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "goatd", "keys", *args], capture_output=True, text=True, timeout=30, check=False
    )


def test_the_command_writes_the_set_and_prints_configs_to_paste(tmp_path: Path) -> None:
    out = tmp_path / "tls"
    done = goatd_keys("--out", str(out), "--robot", "r1", "--host", "goat.local", "--host", "10.0.0.7")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{stem}{suffix}" for stem in ("ca", "robot", "operator") for suffix in (".pem", ".key")
    )
    assert "ca.key" in done.stderr and "off the robot" in done.stderr
    assert "0600 " in done.stdout and f"{out / 'ca.key'}" in done.stdout  # the listing says what was written
    robot, operator = yaml.safe_load_all(done.stdout)  # the whole of stdout is YAML: the listing is comments
    assert robot == {
        "zenoh": {
            "listen": ["tls/0.0.0.0:7447"],
            "tls": {
                "ca": str(out / "ca.pem"),
                "certificate": str(out / "robot.pem"),
                "private_key": str(out / "robot.key"),
            },
            "operators": ["operator"],
        }
    }
    assert operator == {
        "zenoh": {
            "connect": ["tls/goat.local:7447"],
            "tls": {
                "ca": str(out / "ca.pem"),
                "certificate": str(out / "operator.pem"),
                "private_key": str(out / "operator.key"),
            },
        }
    }
    san = extension(load(out / "robot.pem"), x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["goat.local"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.7")]


def test_the_commands_default_validity_is_the_librarys() -> None:
    from goatd.commands import keys as command

    assert command.DEFAULT_DAYS == keys.LEAF_DAYS


@pytest.mark.parametrize(
    ("hostname", "hosts"),
    [
        ("Goat-Pi", ("localhost", "127.0.0.1", "goat-pi", "goat-pi.local")),
        ("goat.lan", ("localhost", "127.0.0.1", "goat.lan")),
        ("odd_name", ("localhost", "127.0.0.1")),  # no DNS name: left out rather than failing the default
        ("localhost", ("localhost", "127.0.0.1")),
    ],
)
def test_the_default_hosts_add_this_machines_name(
    monkeypatch: pytest.MonkeyPatch, hostname: str, hosts: tuple[str, ...]
) -> None:
    from goatd.commands import keys as command

    monkeypatch.setattr(socket, "gethostname", lambda: hostname)
    assert command.default_hosts() == hosts


@pytest.fixture
def root_logger() -> Iterator[None]:
    """The root logger as it was before the test: cli.main configures it for the whole process."""
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_the_command_in_process_names_odd_operators_and_issues_more_from_the_ca(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], root_logger: None
) -> None:
    from goatd import cli

    out = tmp_path / "dir with space"
    assert cli.main(["keys", "--out", str(out), "--robot", "r1", "--operator", "123", "--operator", "yes"]) == 0
    robot, *operators = yaml.safe_load_all(capsys.readouterr().out)
    assert robot["zenoh"]["operators"] == ["123", "yes"]  # still strings, not a number and a boolean
    assert robot["zenoh"]["tls"]["ca"] == str(out / "ca.pem")
    assert [o["zenoh"]["tls"]["certificate"] for o in operators] == [str(out / "123.pem"), str(out / "yes.pem")]

    laptop = tmp_path / "laptop"
    argv = ["keys", "--out", str(laptop), "--ca-dir", str(out), "--operator", "carol", "--host", "::1"]
    assert cli.main(argv) == 0
    (carol,) = yaml.safe_load_all(capsys.readouterr().out)
    assert carol["zenoh"]["connect"] == ["tls/[::1]:7447"]
    assert carol["zenoh"]["tls"]["ca"] == str(laptop / "ca.pem")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "r1"], "--out is required"),
        ([], "--robot is required"),
        (["--robot", "r1", "--operator", "a b"], "operator name 'a b'"),
        (["--robot", "r1", "--host", "10.1"], "host '10.1'"),
        (["--robot", "r1", "--days", "0"], "days"),
        (["--robot", "r1", "--group", MISSING_GROUP], f"group '{MISSING_GROUP}' does not exist"),
        (["--ca-dir", "/nonexistent-goatd-ca", "--operator", "carol"], "cannot read /nonexistent-goatd-ca/ca.pem"),
        (["--ca-dir", "/nonexistent-goatd-ca"], "nothing to issue"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], root_logger: None, argv: list[str], message: str
) -> None:
    from goatd import cli

    out = ["--out", str(tmp_path / "k")] if "--out is required" not in message else []
    assert cli.main(["keys", *out, *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("goatd keys: ") and message in captured.err and captured.err.count("\n") == 1
    assert not (tmp_path / "k").exists()


def test_the_command_refuses_to_overwrite_and_says_how_to(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], root_logger: None
) -> None:
    from goatd import cli

    argv = ["keys", "--out", str(tmp_path / "k"), "--robot", "r1", "--host", "localhost"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    assert cli.main(argv) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert cli.main([*argv, "--overwrite"]) == 0


# --- zenoh accepts them -----------------------------------------------------------------------------------------


def _session(endpoint: str, credentials: Credentials, *, listen: bool) -> zenoh.Session:
    role = "listen" if listen else "connect"
    config = {
        "mode": "peer",
        "listen": {"endpoints": [endpoint] if listen else []},
        "connect": {"endpoints": [] if listen else [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": str(credentials.ca),
                    f"{role}_certificate": str(credentials.certificate),
                    f"{role}_private_key": str(credentials.private_key),
                    "enable_mtls": True,
                },
            }
        },
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def _robot_and_subscriber(made: dict[str, Credentials]) -> tuple[zenoh.Session, zenoh.Subscriber[None], str, list[str]]:
    from goatd.zenoh_session import free_loopback_port

    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    robot = _session(endpoint, made["robot"], listen=True)
    received: list[str] = []
    subscriber = robot.declare_subscriber("goat/r1/cmd/vel", lambda sample: received.append(sample.payload.to_string()))
    return robot, subscriber, endpoint, received


def test_zenoh_links_the_robot_and_an_operator_over_mutual_tls(made: dict[str, Credentials]) -> None:
    robot, subscriber, endpoint, received = _robot_and_subscriber(made)
    try:
        operator = _session(endpoint, made["alice"], listen=False)
        try:
            deadline = time.monotonic() + DELIVERY_TIMEOUT_S
            # Put until it arrives: the robot's subscriber reaches the operator a moment after the link is up.
            while not received and time.monotonic() < deadline:
                operator.put("goat/r1/cmd/vel", "hello")
                time.sleep(0.05)
            assert received and received[0] == "hello"
            # The name the robot's access control would match (cert_common_names) is the operator's CN.
            assert "alice" in [link.auth_identifier for link in robot.info.links()]
        finally:
            operator.close()  # type: ignore[no-untyped-call]
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        robot.close()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("who", ["expired", "stranger"])
def test_zenoh_refuses_an_expired_or_foreign_operator(made: dict[str, Credentials], tmp_path: Path, who: str) -> None:
    ca = made["robot"].ca
    if who == "expired":
        refused = keys.issue(
            tmp_path / "keys",
            ca,
            ca.with_suffix(".key"),
            "alice",
            file_stem="old",
            not_after=datetime.now(UTC) - timedelta(days=1),
        )
    else:  # the right name from a CA the robot never heard of
        refused = keys.robot_and_operators(tmp_path / "other", "r1", ["alice"])["alice"]
    robot, subscriber, endpoint, received = _robot_and_subscriber(made)
    try:
        operator = _session(endpoint, refused, listen=False)  # a peer's open returns; it just never links
        try:
            deadline = time.monotonic() + REFUSAL_WAIT_S
            while time.monotonic() < deadline:
                operator.put("goat/r1/cmd/vel", "hello")
                time.sleep(0.05)
            assert received == []
            assert list(robot.info.links()) == []
        finally:
            operator.close()  # type: ignore[no-untyped-call]
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        robot.close()  # type: ignore[no-untyped-call]
