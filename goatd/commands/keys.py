"""``goatd keys --out DIR --robot ID``: the credentials for Zenoh mutual TLS between the robot and its operators.

Makes a new CA (ca.pem, ca.key), the robot's certificate (robot.pem, robot.key: CN ``robot-<ID>``, SubjectAltName
every ``--host``, which must cover whatever operators put in ``tls/<host>:7447``) and one per ``--operator``
(default one named ``operator``; its CN is the name the robot's ``zenoh.operators`` lists). ``--ca-dir DIR``
instead signs with the CA already in DIR: more operators, or a renewed robot certificate (``--robot``).

Keys are written 0600, certificates 0644, a new DIR 0700, and nothing is overwritten without ``--overwrite``.
``--group G`` lets group G read the robot's key (0640) and its certificates, for a systemd unit with User=goatd.
stdout is a YAML stream: comments listing what was written (paths, modes, owners), then the robot's ``zenoh:``
section and one per operator, ready to paste. Bad input (a name, a host, an existing file, a missing group)
exits 2 with one line on stderr.
"""

from __future__ import annotations

import argparse
import grp
import ipaddress
import json
import pwd
import re
import socket
import stat
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from goatd.keys import Credentials

PORT: Final = 7447
"""Zenoh's usual port: the listen and connect endpoints printed."""
LISTEN_ALL: Final = "0.0.0.0"
DEFAULT_OPERATOR: Final = "operator"
DEFAULT_DAYS: Final = 825
"""goatd.keys.LEAF_DAYS, not imported: building the parser must not load cryptography."""
PLAIN_YAML: Final = re.compile(r"[A-Za-z0-9_/.~+-]+")
"""Characters a flow-style YAML scalar may hold unquoted (no ',', ':', brackets or braces)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # Required, but checked in run() rather than by argparse, so that `goatd keys` alone still parses (test_cli).
    parser.add_argument("--out", type=Path, metavar="DIR", help="where the files go (made 0700 if new); required")
    parser.add_argument(
        "--robot", metavar="ID", help="the robot's id (its config's robot.id); required unless --ca-dir"
    )
    parser.add_argument(
        "--host",
        action="append",
        metavar="H",
        help="a DNS name or IP address operators reach the robot by, for its certificate; repeatable "
        "(default: localhost, 127.0.0.1, this machine's hostname and <hostname>.local)",
    )
    parser.add_argument(
        "--operator",
        action="append",
        metavar="NAME",
        help=f"an operator's certificate, NAME its common name; repeatable (default: {DEFAULT_OPERATOR}; "
        "none with --ca-dir)",
    )
    parser.add_argument(
        "--days",
        type=int,
        default=DEFAULT_DAYS,
        help=f"validity of the robot's and operators' certificates (default: {DEFAULT_DAYS})",
    )
    parser.add_argument(
        "--group", help="let this group (the service's, e.g. goatd) read the robot's key and certificates"
    )
    parser.add_argument(
        "--ca-dir",
        type=Path,
        metavar="DIR",
        help="sign with the CA in DIR (ca.pem, ca.key) instead of making a new one",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing files")


def run(args: argparse.Namespace) -> int:
    from goatd import keys

    hosts = tuple(args.host) if args.host else default_hosts()
    try:
        if args.out is None:
            raise keys.KeysError("--out is required")
        # Absolute: the printed configs are read by processes started elsewhere (a systemd unit's cwd is /).
        out = args.out.absolute()
        ca_dir = None if args.ca_dir is None else args.ca_dir.absolute()
        if ca_dir is None:
            if args.robot is None:
                raise keys.KeysError("--robot is required (or --ca-dir, to sign with an existing CA)")
            operators = tuple(args.operator or (DEFAULT_OPERATOR,))
            made = keys.robot_and_operators(
                out,
                args.robot,
                operators,
                hosts=hosts,
                days=args.days,
                group=args.group,
                overwrite=args.overwrite,
            )
        else:
            operators = tuple(args.operator or ())
            made = keys.from_existing_ca(
                out,
                ca_dir,
                robot_id=args.robot,
                operators=operators,
                hosts=hosts,
                days=args.days,
                group=args.group,
                overwrite=args.overwrite,
            )
        blocked = [] if args.group is None else keys.unreachable_by_group(made["robot"].private_key, args.group)
    except keys.KeysError as exc:
        print(f"goatd keys: {exc}", file=sys.stderr)
        return 2  # bad input, as for argparse's usage errors
    for directory in blocked:
        print(
            f"goatd keys: warning: group {args.group} cannot pass through {directory}: the service will not reach "
            f"{made['robot'].private_key}; move the robot's files, or chmod o+x {directory}",
            file=sys.stderr,
        )
    if ca_dir is None:
        print(
            f"goatd keys: warning: {out / 'ca.key'} can sign certificates the robot trusts: once the operators' "
            "certificates are issued, move it (and the operators' keys) off the robot, e.g. to the machine that "
            "will issue more with --ca-dir",
            file=sys.stderr,
        )
    print(report(made, hosts, new_ca=ca_dir is None), end="")
    return 0


def default_hosts() -> tuple[str, ...]:
    """localhost, 127.0.0.1, and this machine's name, bare and with mDNS's .local (Raspberry Pi OS answers it)
    unless it is already a dotted name: whichever an operator on the LAN is likely to type."""
    from goatd import keys

    hosts = list(keys.DEFAULT_HOSTS)
    name = socket.gethostname().lower()
    if _loopback(name):  # a machine not yet named: nothing to add
        return tuple(hosts)
    for candidate in (name, f"{name}.local") if "." not in name else (name,):
        try:
            keys.san_entry(candidate)
        except keys.KeysError:
            continue  # an odd hostname (an underscore) is no DNS name: leave it out rather than fail
        if candidate not in hosts:
            hosts.append(candidate)
    return tuple(hosts)


def report(made: dict[str, Credentials], hosts: Sequence[str], *, new_ca: bool) -> str:
    """The YAML stream printed: what was written as comments, then the zenoh sections, one document each."""
    from goatd import keys

    ca = next(iter(made.values())).ca
    files = [ca, *(path for c in made.values() for path in (c.certificate, c.private_key))]
    if new_ca:
        files.insert(1, ca.with_suffix(keys.KEY_SUFFIX))
    lines = ["# goatd keys: the files (mode owner:group path)"]
    names = {c.certificate: c.common_name for c in made.values()}
    for path in files:
        st = path.stat()
        owner = f"{_user(st.st_uid)}:{_group(st.st_gid)}"
        note = f"  # CN {names[path]}" if path in names else ""
        lines.append(f"#   {stat.S_IMODE(st.st_mode):04o} {owner} {path}{note}")
    operators = [name for name in made if name != keys.ROBOT_STEM]
    documents = []
    robot = made.get(keys.ROBOT_STEM)
    if robot is not None:
        allowed = ", ".join(_scalar(name) for name in operators)
        why = "common names allowed to command" + ("" if new_ca else ": add those issued before")
        documents.append(
            [
                "# the robot's config:",
                "zenoh:",
                f'  listen: ["tls/{LISTEN_ALL}:{PORT}"]',
                f"  tls: {_tls(robot)}",
                f"  operators: [{allowed}]  # {why}",
            ]
        )
    connect = f"tls/{keys.endpoint_host(_reachable_host(hosts))}:{PORT}"
    for name in operators:
        documents.append(
            [
                f"# operator {name}'s config (ca.pem, {name}.pem and {name}.key go to its machine):",
                "zenoh:",
                f"  connect: [{_scalar(connect)}]",
                f"  tls: {_tls(made[name])}",
            ]
        )
    return "\n".join(lines + ["---\n" + "\n".join(document) for document in documents]) + "\n"


def _reachable_host(hosts: Sequence[str]) -> str:
    """The first host that is not loopback, which an operator on another machine can use; else the first."""
    return next((host for host in hosts if not _loopback(host)), hosts[0])


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.removeprefix("[").removesuffix("]")).is_loopback
    except ValueError:
        return host.lower() == "localhost" or host.lower().endswith(".localhost")  # RFC 6761


def _tls(credentials: Credentials) -> str:
    return (
        f"{{ca: {_scalar(str(credentials.ca))}, certificate: {_scalar(str(credentials.certificate))}, "
        f"private_key: {_scalar(str(credentials.private_key))}}}"
    )


def _scalar(text: str) -> str:
    """``text`` as a YAML flow scalar: bare where YAML reads it back as that string, else double-quoted (JSON's
    quoting is YAML's): a name like ``123`` or ``yes`` must stay a string."""
    import yaml

    if PLAIN_YAML.fullmatch(text) and yaml.safe_load(text) == text:
        return text
    return json.dumps(text)


def _user(uid: int) -> str:
    try:
        return pwd.getpwuid(uid).pw_name
    except KeyError:
        return str(uid)


def _group(gid: int) -> str:
    try:
        return grp.getgrgid(gid).gr_name
    except KeyError:
        return str(gid)
