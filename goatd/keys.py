"""Credentials for Zenoh mutual TLS between the robot's daemon and its operators: a private CA and its certificates.

Why a private CA: zenoh (rustls) checks both ends of a ``tls/`` link against one root certificate, and its access
control names a peer by its certificate's Common Name (``cert_common_names``), so the robot trusts exactly the
operators its own CA signed, and tells them apart by name. An expired certificate, or one from another CA, is
refused during the handshake, before zenoh sees the peer.

What rustls/webpki insist on, hence what every certificate here carries:

- ECDSA P-256 keys, SHA-256 signatures (small, fast on the Pi, and supported by every rustls build);
- the CA: BasicConstraints(ca, path_length=0) and KeyUsage(keyCertSign, cRLSign), both critical;
- a leaf: BasicConstraints(ca=False), KeyUsage(digitalSignature) (TLS 1.3 signs, it never encrypts to the key),
  ExtendedKeyUsage serverAuth *and* clientAuth (a zenoh peer may listen and connect, so either role must
  verify), SubjectAltName, and Subject/Authority key identifiers. The robot's SAN holds the host names and IP
  addresses operators connect to: webpki matches the endpoint's host against the SAN only, never the CN.

Files are PEM; private keys are unencrypted PKCS#8 (what zenoh reads), created with mode 0600 from the start (no
window in which another user could open them), certificates 0644, a new directory 0700. Nothing is overwritten
unless asked to, and every writing function checks all its targets before it writes the first, so a refusal
leaves no half-made set behind.
"""

from __future__ import annotations

import grp
import ipaddress
import os
import re
import secrets
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Final

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec, rsa
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from goatd.base.errors import GoatdError

NAME_PATTERN: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""A common name that is also a safe file stem: 1-64 characters (X.509's limit on a CN), never starting with '.'
or '-' (no hidden files, nothing a shell tool takes for an option)."""
ROBOT_ID_PATTERN: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
"""The config's robot.id (goatd/daemon/config.py), which this layer may not import."""
DNS_LABEL: Final = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")
MAX_DNS_NAME_CHARS: Final = 253

CA_STEM: Final = "ca"
ROBOT_STEM: Final = "robot"
ROBOT_CN_PREFIX: Final = "robot-"
CERTIFICATE_SUFFIX: Final = ".pem"
KEY_SUFFIX: Final = ".key"
DEFAULT_CA_NAME: Final = "goatd robot CA"
DEFAULT_HOSTS: Final = ("localhost", "127.0.0.1")
CA_DAYS: Final = 3650
LEAF_DAYS: Final = 825
"""The longest validity Apple's TLS stack accepts; short enough that a lost laptop's key stops working."""

KEY_MODE: Final = 0o600
GROUP_KEY_MODE: Final = 0o640
CERTIFICATE_MODE: Final = 0o644
DIR_MODE: Final = 0o700

BACKDATE: Final = timedelta(hours=1)
"""How far before now a certificate starts: a machine whose clock is a little behind the issuer's (the Pi keeps
time without a battery only until NTP answers) still accepts a certificate made a moment ago."""


class KeysError(GoatdError):
    """The credentials cannot be made as asked: a bad name, host or validity, a file that exists, a missing group."""


@dataclass(frozen=True, slots=True)
class Credentials:
    """One side's files for a zenoh ``tls`` link."""

    ca: Path
    """The CA certificate (PEM) that signed this one: what the other side's certificate is checked against."""
    certificate: Path
    """PEM."""
    private_key: Path
    """PEM, PKCS#8, mode 0600 (0640 once shared with a group)."""
    common_name: str


def check_name(name: str, what: str = "name") -> str:
    """``name`` if it can be a certificate's CN and a file stem (NAME_PATTERN), else KeysError."""
    if not NAME_PATTERN.fullmatch(name):
        raise KeysError(
            f"{what} {name!r} must be 1-64 letters, digits, '-', '_' or '.', starting with a letter or digit"
        )
    return name


def robot_common_name(robot_id: str) -> str:
    """``robot-<robot_id>``: the robot's CN, which its operators' ACLs and logs see."""
    if not ROBOT_ID_PATTERN.fullmatch(robot_id):
        raise KeysError(
            f"robot id {robot_id!r} must be 1-64 letters, digits, '-' or '_', starting with one of the first two"
        )
    common_name = ROBOT_CN_PREFIX + robot_id
    if len(common_name) > 64:
        raise KeysError(
            f"robot id {robot_id!r} is too long for a certificate: at most {64 - len(ROBOT_CN_PREFIX)} characters"
        )
    return common_name


def san_entry(host: str) -> x509.IPAddress | x509.DNSName:
    """A SubjectAltName entry for ``host``: an IPv4/IPv6 address (``[::1]`` too) or an ASCII DNS name.

    An address must be an IP entry, not a DNS name, or webpki never matches it against an ``tls/<ip>:port``
    endpoint; a name is kept in lower case (matching is case-insensitive) so that duplicates are seen.
    """
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        address = ipaddress.ip_address(bare)
    except ValueError:
        pass
    else:
        if isinstance(address, ipaddress.IPv6Address) and address.scope_id:
            raise KeysError(f"host {host!r}: a certificate cannot name an IPv6 zone (%{address.scope_id})")
        return x509.IPAddress(address)
    labels = host.split(".")
    if (
        bare != host
        or len(host) > MAX_DNS_NAME_CHARS
        or not all(DNS_LABEL.fullmatch(label) for label in labels)
        or labels[-1].isdigit()  # "10.0.0.300", "10.1": a mistyped address, not a name
    ):
        raise KeysError(
            f"host {host!r} is neither an IP address nor a DNS name (letters, digits and '-' between dots; "
            "write an international name in its xn-- form)"
        )
    return x509.DNSName(host.lower())


def san_entries(hosts: Sequence[str]) -> list[x509.GeneralName]:
    """Every host's SAN entry, each once, in the given order."""
    entries: list[x509.GeneralName] = []
    for host in hosts:
        entry = san_entry(host)
        if entry not in entries:
            entries.append(entry)
    return entries


def endpoint_host(host: str) -> str:
    """``host`` as written in a zenoh endpoint: an IPv6 address in brackets (``tls/[::1]:7447``)."""
    entry = san_entry(host)
    if isinstance(entry, x509.IPAddress) and entry.value.version == 6:
        return f"[{entry.value}]"
    return str(entry.value)


def group_id(group: str) -> int:
    """The id of ``group``, which this process may give its files to (root, or a member), else KeysError."""
    try:
        gid = grp.getgrnam(group).gr_gid
    except KeyError:
        raise KeysError(f"group {group!r} does not exist (e.g. sudo groupadd --system {group})") from None
    if os.geteuid() != 0 and gid != os.getegid() and gid not in os.getgroups():
        raise KeysError(f"cannot give files to group {group!r}: this user is not in it (run as root, or join it)")
    return gid


def create_ca(
    out_dir: Path, *, name: str = DEFAULT_CA_NAME, days: int = CA_DAYS, overwrite: bool = False
) -> tuple[Path, Path]:
    """Writes out_dir/ca.pem and out_dir/ca.key (0600) and returns them in that order; refuses to overwrite
    existing files (KeysError) unless ``overwrite``."""
    if not 1 <= len(name) <= 64 or not name.isprintable():
        raise KeysError(f"CA name {name!r} must be 1-64 printable characters")
    _check_days(days)
    certificate_path, key_path = _paths(out_dir, CA_STEM)
    _refuse_existing([certificate_path, key_path], overwrite)
    _ensure_dir(out_dir)
    key = ec.generate_private_key(ec.SECP256R1())
    start = datetime.now(UTC) - BACKDATE
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    certificate = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + BACKDATE + timedelta(days=days))
        # path_length=0: it signs leaves only, so a leaked leaf key can never mint certificates.
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(key_cert_sign=True, crl_sign=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write(key_path, _key_pem(key), KEY_MODE, overwrite=overwrite)
    _write(
        certificate_path, certificate.public_bytes(serialization.Encoding.PEM), CERTIFICATE_MODE, overwrite=overwrite
    )
    return certificate_path, key_path


def issue(
    out_dir: Path,
    ca_certificate: Path,
    ca_key: Path,
    common_name: str,
    *,
    file_stem: str | None = None,
    hosts: Sequence[str] = (),
    days: int = LEAF_DAYS,
    not_before: datetime | None = None,
    not_after: datetime | None = None,
    overwrite: bool = False,
) -> Credentials:
    """A certificate for ``common_name`` signed by the CA: out_dir/<file_stem or common_name>.pem and .key.

    ``hosts`` are its SAN entries (IP addresses or DNS names); without any, the SAN is the DNS name
    ``common_name`` where that is one (for an operator's peer that listens too), else ``urn:goatd:<common_name>``
    (webpki wants a SAN in every leaf; ``alice_laptop`` is no DNS name). It is valid from BACKDATE before
    now for ``days``; ``not_before`` / ``not_after`` (timezone-aware) pin either end, the other then ``days``
    away (so ``not_after`` in the past alone makes an expired certificate).
    """
    check_name(common_name, "common name")
    stem = check_name(file_stem or common_name, "file stem")
    if stem == CA_STEM:
        raise KeysError(f"file stem {stem!r} would replace the CA's own files; choose another")
    sans = san_entries(hosts) if hosts else _default_sans(common_name)
    start, end = _validity(days, not_before, not_after)
    certificate_path, key_path = _paths(out_dir, stem)
    _refuse_existing([certificate_path, key_path], overwrite)
    ca, signer = _load_ca(ca_certificate, ca_key)
    _ensure_dir(out_dir)
    key = ec.generate_private_key(ec.SECP256R1())
    certificate = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_key_usage(digital_signature=True), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .add_extension(x509.SubjectAlternativeName(sans), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(_authority_key_identifier(ca, signer), critical=False)
        .sign(signer, hashes.SHA256())
    )
    _write(key_path, _key_pem(key), KEY_MODE, overwrite=overwrite)
    _write(
        certificate_path, certificate.public_bytes(serialization.Encoding.PEM), CERTIFICATE_MODE, overwrite=overwrite
    )
    return Credentials(ca=ca_certificate, certificate=certificate_path, private_key=key_path, common_name=common_name)


def robot_and_operators(
    out_dir: Path,
    robot_id: str,
    operators: Sequence[str],
    *,
    hosts: Sequence[str] = DEFAULT_HOSTS,
    days: int = LEAF_DAYS,
    group: str | None = None,
    overwrite: bool = False,
) -> dict[str, Credentials]:
    """The whole set in one directory: a new CA, the robot's certificate (CN ``robot-<robot_id>``, file stem
    ``robot``, SAN ``hosts``) and one per operator (CN and file stem its name). Returns {"robot": ...,
    "<operator>": ...}. ``group``: see :func:`share_with_group`. The CA outlives every certificate it signs."""
    plan = _plan(
        out_dir,
        robot_id=robot_id,
        operators=operators,
        hosts=hosts,
        days=days,
        group=group,
        overwrite=overwrite,
        with_ca=True,
    )
    ca_certificate, ca_key = create_ca(out_dir, days=max(CA_DAYS, days), overwrite=overwrite)
    return _issue_all(plan, ca_certificate, ca_key)


def from_existing_ca(
    out_dir: Path,
    ca_dir: Path,
    *,
    robot_id: str | None = None,
    operators: Sequence[str] = (),
    hosts: Sequence[str] = DEFAULT_HOSTS,
    days: int = LEAF_DAYS,
    group: str | None = None,
    overwrite: bool = False,
) -> dict[str, Credentials]:
    """More certificates from the CA in ca_dir (ca.pem, ca.key): the robot's (a renewal, or new hosts) when
    ``robot_id`` is given, and one per operator, as :func:`robot_and_operators` names them. Unless out_dir is
    ca_dir, ca.pem is copied into it, so that each directory holds all that its side needs."""
    if robot_id is None and not operators:
        raise KeysError("nothing to issue: name the robot, or at least one operator")
    plan = _plan(
        out_dir,
        robot_id=robot_id,
        operators=operators,
        hosts=hosts,
        days=days,
        group=group,
        overwrite=overwrite,
        with_ca=False,
    )
    ca_certificate, ca_key = _paths(ca_dir, CA_STEM)
    _load_ca(ca_certificate, ca_key)  # a bad CA is refused before anything is written
    copy = out_dir / ca_certificate.name
    if _same_file(copy, ca_certificate):
        copy = ca_certificate
    else:
        data = _read(ca_certificate)
        if not (copy.exists() and _read(copy) == data):
            _ensure_dir(out_dir)
            _write(copy, data, CERTIFICATE_MODE, overwrite=overwrite)
    return _issue_all(plan, copy, ca_key)


def share_with_group(robot: Credentials, group: str) -> None:
    """Lets ``group`` (the systemd unit's, User=goatd or SupplementaryGroups=) read the robot's files, and nobody
    else its key: the key becomes 0640 and, like the robot's and the CA's certificates, the group's; the
    directory gets the group's search permission (g+x) unless anyone may already pass through it.
    """
    gid = group_id(group)
    try:
        for path in (robot.ca, robot.certificate, robot.private_key):
            os.chown(path, -1, gid)
        os.chmod(robot.private_key, GROUP_KEY_MODE)  # only now, with the group already the right one
        directory = robot.private_key.parent
        st = directory.stat()
        if not st.st_mode & stat.S_IXOTH:
            if st.st_gid != gid:
                os.chown(directory, -1, gid)
            os.chmod(directory, stat.S_IMODE(st.st_mode) | stat.S_IXGRP)
    except OSError as exc:
        raise KeysError(f"cannot give {exc.filename} to group {group!r}: {exc.strerror}") from None


def unreachable_by_group(path: Path, group: str) -> list[Path]:
    """The directories from / down to ``path``'s that a member of ``group`` who owns none of them cannot pass
    through (no search permission for others, nor for the group where it is the directory's): a service in
    that group could not open ``path``, whatever the file's own mode."""
    gid = group_id(group)
    directory = path.resolve().parent
    blocked: list[Path] = []
    for step in (*reversed(directory.parents), directory):
        try:
            st = step.stat()
        except OSError:
            continue
        if not (st.st_mode & stat.S_IXOTH or (st.st_gid == gid and st.st_mode & stat.S_IXGRP)):
            blocked.append(step)
    return blocked


@dataclass(frozen=True, slots=True)
class _Plan:
    """Validated arguments of a set, checked in full before its first file is written."""

    out_dir: Path
    robot_common_name: str | None
    operators: tuple[str, ...]
    hosts: tuple[str, ...]
    days: int
    group: str | None
    overwrite: bool


def _plan(
    out_dir: Path,
    *,
    robot_id: str | None,
    operators: Sequence[str],
    hosts: Sequence[str],
    days: int,
    group: str | None,
    overwrite: bool,
    with_ca: bool,
) -> _Plan:
    robot_cn = None if robot_id is None else robot_common_name(robot_id)
    if isinstance(operators, str):
        raise KeysError("operators must be a sequence of names, not one string")
    for name in operators:
        check_name(name, "operator name")
        if name in (CA_STEM, ROBOT_STEM, robot_cn):
            raise KeysError(f"operator name {name!r} is taken by the CA's or the robot's files or name")
    if len(set(operators)) != len(operators):
        raise KeysError(f"operator names must differ: {list(operators)}")
    if robot_cn is not None and not hosts:
        raise KeysError("the robot's certificate needs at least one host that operators connect to")
    san_entries(hosts)
    _check_days(days)
    if group is not None:
        if robot_cn is None:
            raise KeysError("a group is for the robot's files, and no robot certificate is being made")
        group_id(group)
    stems = ([CA_STEM] if with_ca else []) + ([ROBOT_STEM] if robot_cn else []) + list(operators)
    _refuse_existing([path for stem in stems for path in _paths(out_dir, stem)], overwrite)
    return _Plan(out_dir, robot_cn, tuple(operators), tuple(hosts), days, group, overwrite)


def _issue_all(plan: _Plan, ca_certificate: Path, ca_key: Path) -> dict[str, Credentials]:
    made: dict[str, Credentials] = {}
    if plan.robot_common_name is not None:
        made[ROBOT_STEM] = issue(
            plan.out_dir,
            ca_certificate,
            ca_key,
            plan.robot_common_name,
            file_stem=ROBOT_STEM,
            hosts=plan.hosts,
            days=plan.days,
            overwrite=plan.overwrite,
        )
        if plan.group is not None:
            share_with_group(made[ROBOT_STEM], plan.group)
    for name in plan.operators:
        made[name] = issue(plan.out_dir, ca_certificate, ca_key, name, days=plan.days, overwrite=plan.overwrite)
    return made


def _paths(out_dir: Path, stem: str) -> tuple[Path, Path]:
    return out_dir / (stem + CERTIFICATE_SUFFIX), out_dir / (stem + KEY_SUFFIX)


def _check_days(days: int) -> None:
    if isinstance(days, bool) or not isinstance(days, int) or days < 1:
        raise KeysError(f"days must be a whole number >= 1, got {days!r}")


def _validity(days: int, not_before: datetime | None, not_after: datetime | None) -> tuple[datetime, datetime]:
    _check_days(days)
    for moment in (not_before, not_after):
        if moment is not None and moment.utcoffset() is None:
            raise KeysError(f"{moment} has no time zone: give not_before/not_after as aware datetimes (e.g. UTC)")
    length = timedelta(days=days)
    if not_before is not None:
        start, end = not_before, not_after or not_before + length
    elif not_after is not None:
        start, end = not_after - length, not_after
    else:
        start = datetime.now(UTC) - BACKDATE
        end = start + BACKDATE + length
    if end <= start:
        raise KeysError(f"not_after ({end}) must come after not_before ({start})")
    return start, end


def _default_sans(common_name: str) -> list[x509.GeneralName]:
    try:
        return [san_entry(common_name)]
    except KeysError:
        # A name like "alice_laptop" is no DNS name; a URI still gives the SAN webpki wants of every leaf.
        return [x509.UniformResourceIdentifier(f"urn:goatd:{common_name}")]


def _key_usage(
    *, digital_signature: bool = False, key_cert_sign: bool = False, crl_sign: bool = False
) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=digital_signature,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=key_cert_sign,
        crl_sign=crl_sign,
        encipher_only=False,
        decipher_only=False,
    )


def _authority_key_identifier(
    ca: x509.Certificate, signer: ec.EllipticCurvePrivateKey | rsa.RSAPrivateKey
) -> x509.AuthorityKeyIdentifier:
    """The CA's own key identifier where it states one (a CA made elsewhere may compute it differently), else
    the usual hash of its public key."""
    try:
        ski = ca.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    except x509.ExtensionNotFound:
        return x509.AuthorityKeyIdentifier.from_issuer_public_key(signer.public_key())
    return x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ski)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _load_ca(
    certificate_path: Path, key_path: Path
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey | rsa.RSAPrivateKey]:
    """The CA's certificate and key, checked to be a usable pair: a CA, unexpired, the key its own."""
    try:
        certificate = x509.load_pem_x509_certificate(_read(certificate_path))
    except ValueError:
        raise KeysError(f"{certificate_path} is not a PEM certificate") from None
    try:
        key = serialization.load_pem_private_key(_read(key_path), password=None)
    except TypeError:
        raise KeysError(f"{key_path} is encrypted; goatd keys reads only an unencrypted CA key") from None
    except ValueError:
        raise KeysError(f"{key_path} is not a PEM private key") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey | rsa.RSAPrivateKey):
        raise KeysError(f"{key_path}: a {type(key).__name__} CA key is not supported (ECDSA or RSA)")
    spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    if key.public_key().public_bytes(*spki) != certificate.public_key().public_bytes(*spki):
        raise KeysError(f"{key_path} is not the private key of {certificate_path}")
    try:
        is_ca = certificate.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    except x509.ExtensionNotFound:
        is_ca = False
    if not is_ca:
        raise KeysError(f"{certificate_path} is not a CA certificate (no BasicConstraints ca=True)")
    if certificate.not_valid_after_utc <= datetime.now(UTC):
        raise KeysError(f"the CA {certificate_path} expired on {certificate.not_valid_after_utc:%Y-%m-%d}")
    return certificate, key


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise KeysError(f"cannot read {path}: {exc.strerror}") from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _refuse_existing(paths: Sequence[Path], overwrite: bool) -> None:
    existing = [str(path) for path in paths if os.path.lexists(path)]
    if existing and not overwrite:
        raise KeysError(f"refusing to overwrite {', '.join(existing)} (--overwrite, or overwrite=True, replaces)")


def _ensure_dir(out_dir: Path) -> None:
    """out_dir, made 0700 if missing (its missing parents get the umask's usual mode: they hold no secrets)."""
    if out_dir.is_dir():
        return
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        out_dir.mkdir(mode=DIR_MODE)
        os.chmod(out_dir, DIR_MODE)  # mkdir's mode passes through the umask; this is exact
    except FileExistsError:
        raise KeysError(f"{out_dir} exists and is not a directory") from None
    except OSError as exc:
        raise KeysError(f"cannot create {exc.filename}: {exc.strerror}") from None


def _write(path: Path, data: bytes, mode: int, *, overwrite: bool) -> None:
    """``data`` into a new file ``path`` of exactly ``mode``. Replacing one writes a new file beside it and renames
    it over the old, so that the old key stays whole until the new one is, and no reader ever sees a mix."""
    if not overwrite:
        _create(path, data, mode)
        return
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    _create(temporary, data, mode)
    try:
        os.replace(temporary, path)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        raise KeysError(f"cannot replace {path}: {exc.strerror}") from None


def _create(path: Path, data: bytes, mode: int) -> None:
    # O_EXCL: never a file that appeared since the check, nor through a symbolic link; the mode is the file's
    # from its first moment, so a key is never readable by others, not even empty.
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, mode)
    except FileExistsError:
        raise KeysError(f"refusing to overwrite {path} (--overwrite, or overwrite=True, replaces)") from None
    except OSError as exc:
        raise KeysError(f"cannot write {path}: {exc.strerror}") from None
    try:
        os.fchmod(fd, mode)  # the umask may have removed bits (0644 -> 0600 under umask 077); never adds any
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    except OSError as exc:
        os.close(fd)
        path.unlink(missing_ok=True)
        raise KeysError(f"cannot write {path}: {exc.strerror}") from None
    os.close(fd)
