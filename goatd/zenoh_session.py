"""The ``zenoh:`` configuration section and the one place that opens a Zenoh session from it.

Every goatd process that talks Zenoh (the daemon, the simulator's motion capture, the subscriber, the recorder)
opens its session here, so that mode, endpoints, scouting and credentials are set the same way everywhere and
tests can keep everything on loopback by configuration alone.

Who may command the robot. Zenoh checks it, below goatd, on every message:

* ``tls`` (the default on the robot, ``config/goatd.yaml``): mutual TLS. The robot listens on ``tls/`` endpoints
  only, and each peer must present a certificate from the robot's CA (``goatd keys`` makes them). The
  certificate's Common Name is who the peer is. It is the default because it also encrypts: telemetry and
  commands cross shared Wi-Fi, and a password alone would protect nothing of that.
* ``usrpwd``: user names and passwords (Zenoh's challenge-response over plain TCP, not encrypted), for a bench
  where certificates are impractical.
* neither: commands are open to any peer that reaches the daemon. The daemon says so loudly (its log and
  ``diag.security``) whenever it listens beyond loopback that way.

With ``tls`` or ``usrpwd`` the daemon's session gets Zenoh's access control (:func:`robot_access_control`), which
denies by default. ``operators`` (Common Names or user names) may put on ``goat/<id>/cmd/**`` and query
``goat/<id>/config``. ``readers`` (empty: every authenticated peer) may subscribe to the rest and see its
liveliness. A denied message is dropped inside Zenoh: goatd never sees it, so it cannot count it. The PyPI build
of zenoh has no statistics for it either; Zenoh's own trace log has each one.
"""

from __future__ import annotations

import dataclasses
import json
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from goatd.base.errors import GoatdError
from goatd.base.schema import setting

ENDPOINT_PATTERN = r"(tcp|udp|tls|quic|unixsock-stream|ws)/.+"


class ZenohError(GoatdError):
    """A Zenoh session could not be opened with the configured settings."""


@dataclass(frozen=True, slots=True)
class TlsSettings:
    ca: str = setting(doc="the CA certificate (PEM) that signed the robot's and the operators' certificates")
    certificate: str = setting(doc="this process's certificate (PEM): the robot's, or an operator's (goatd keys)")
    private_key: str = setting(doc="its private key (PEM; readable by this process only)")


@dataclass(frozen=True, slots=True)
class UserPasswordSettings:
    users_file: str = setting(
        "", doc="the robot's: a file of user:password lines, the operators and readers it admits (empty: connects only)"
    )
    user: str = setting("", doc="the name this process logs in with when it connects")
    password_file: str = setting("", doc="a file holding that user's password (the password is never in the config)")

    def problems(self) -> list[tuple[str, str]]:
        if bool(self.user) != bool(self.password_file):
            return [("user", "a user needs its password_file, and a password_file its user")]
        return []


def credential_files(settings: ZenohSettings) -> list[Path]:
    """The files the session's credentials name. Checked when a session opens, not when the config loads: the
    robot's config names /etc/goatd/keys, which a workstation checking or editing it need not have."""
    names: list[str] = []
    if settings.tls is not None:
        names += [settings.tls.ca, settings.tls.certificate, settings.tls.private_key]
    if settings.usrpwd is not None:
        names += [n for n in (settings.usrpwd.users_file, settings.usrpwd.password_file) if n]
    return [Path(n).expanduser() for n in names]


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    mode: str = setting(
        "peer",
        doc="peer (talk directly to others), client (through a router) or router",
        choices=("peer", "client", "router"),
    )
    connect: tuple[str, ...] = setting((), doc="endpoints to connect to, e.g. tcp/192.168.1.10:7447")
    listen: tuple[str, ...] = setting((), doc="endpoints to listen on, e.g. tcp/0.0.0.0:7447 (empty: zenoh's default)")
    multicast_scouting: bool = setting(
        True, doc="find peers on the LAN by UDP multicast (off for loopback-only tests and isolated networks)"
    )
    observe: tuple[str, ...] = setting(
        (), doc="where goatd sub and goatd record connect instead of listening (the robot's: the daemon's, on loopback)"
    )
    tls: TlsSettings | None = setting(None, doc="mutual TLS: who this process is, and the CA it trusts")
    usrpwd: UserPasswordSettings | None = setting(None, doc="user/password authentication (not encrypted)")
    operators: tuple[str, ...] = setting(
        (), doc="the robot's: certificate Common Names or user names allowed to command it and query its config"
    )
    readers: tuple[str, ...] = setting(
        (),
        doc="the robot's: names allowed to read its telemetry besides the operators (empty: every authenticated peer)",
    )

    @property
    def authentication(self) -> str:
        """tls, usrpwd or open (no credentials: any peer that reaches the session)."""
        return "tls" if self.tls is not None else "usrpwd" if self.usrpwd is not None else "open"

    def problems(self) -> list[tuple[str, str]]:
        found = []
        for key in ("connect", "listen", "observe"):
            for endpoint in getattr(self, key):
                if not re.fullmatch(ENDPOINT_PATTERN, endpoint):
                    found.append((key, f"expected an endpoint like tcp/127.0.0.1:7447, found {endpoint!r}"))
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            found.append(("connect", "expected a router endpoint: a client without scouting finds no router"))
        if self.tls is not None and self.usrpwd is not None:
            found.append(("tls", "choose one of tls and usrpwd"))
        if self.tls is not None:
            found += [("listen", f"with tls, listen on tls/ endpoints only, found {e!r}") for e in self.listen
                      if not e.startswith("tls/")]  # fmt: skip
        if (self.operators or self.readers) and self.authentication == "open":
            found.append(("operators", "operators and readers need tls or usrpwd: without them nobody is identified"))
        return found


def listens_beyond_loopback(settings: ZenohSettings) -> bool:
    """Whether other machines can reach the session: an endpoint not on 127.0.0.1 / ::1 / localhost, or none
    given (zenoh's default listens on every interface), or multicast scouting on."""
    if settings.multicast_scouting or not settings.listen:
        return True
    return any(_host(endpoint) not in ("127.0.0.1", "::1", "[::1]", "localhost") for endpoint in settings.listen)


def _host(endpoint: str) -> str:
    address = endpoint.split("/", 1)[1].split("#", 1)[0]
    return address.rsplit(":", 1)[0]


def observer(settings: ZenohSettings) -> ZenohSettings:
    """The settings for a process that watches the robot from the robot itself (goatd sub, goatd record): with
    ``observe`` set (the robot's config: the daemon's own endpoints on loopback), connect there and listen
    nowhere, as the daemon's port is the daemon's. Otherwise the settings as they are."""
    if not settings.observe:
        return settings
    return dataclasses.replace(settings, listen=(), connect=settings.observe, multicast_scouting=False)


def robot_access_control(settings: ZenohSettings, robot_id: str) -> dict[str, Any]:
    """Zenoh's ``access_control`` block for the daemon of ``robot_id`` (see the module docstring). Flows are seen
    from the daemon: ingress what a peer sends it, egress what it sends a peer."""
    robot = f"goat/{robot_id}"
    rules = [
        _rule("cmd_in", ["put"], "ingress", [f"{robot}/cmd/**"]),
        _rule("cmd_offered", ["declare_subscriber"], "egress", [f"{robot}/cmd/**"]),
        _rule("config_in", ["query"], "ingress", [f"{robot}/config"]),
        _rule("config_out", ["declare_queryable", "reply"], "egress", [f"{robot}/config"]),
        _rule("telemetry_subscribe", ["declare_subscriber"], "ingress", [f"{robot}/**"]),
        _rule("telemetry_out", ["put"], "egress", [f"{robot}/**"]),
        _rule("alive_in", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", [f"{robot}/**"]),
        _rule("alive_out", ["liveliness_token", "reply"], "egress", [f"{robot}/**"]),
    ]
    names = "cert_common_names" if settings.tls is not None else "usernames"
    readers: dict[str, Any] = {"id": "readers"}
    if settings.readers:
        readers[names] = sorted(set(settings.readers) | set(settings.operators))
    subjects = [readers]
    policies = [{"id": "read", "rules": [r["id"] for r in rules[4:]], "subjects": ["readers"]}]
    if settings.operators:
        subjects.append({"id": "operators", names: list(settings.operators)})
        policies.append({"id": "command", "rules": [r["id"] for r in rules[:4]], "subjects": ["operators"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 free right now (the OS's choice), for loopback sessions in demos and tests."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def loopback(port: int, *, connect_ports: tuple[int, ...] = ()) -> ZenohSettings:
    """A peer that listens on 127.0.0.1:``port`` and connects to the given loopback ports, without scouting."""
    return ZenohSettings(
        mode="peer",
        listen=(f"tcp/127.0.0.1:{port}",),
        connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect_ports),
        multicast_scouting=False,
    )


def zenoh_config(settings: ZenohSettings, *, robot_id: str | None = None) -> zenoh.Config:
    """The session's config; ``robot_id``: the daemon's own session, which enforces who may command it."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.mode))
    if settings.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    if settings.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    if settings.tls is not None:
        tls = settings.tls
        paths = {name: str(Path(getattr(tls, name)).expanduser()) for name in ("ca", "certificate", "private_key")}
        link = {
            "root_ca_certificate": paths["ca"],
            "listen_certificate": paths["certificate"],
            "listen_private_key": paths["private_key"],
            "connect_certificate": paths["certificate"],
            "connect_private_key": paths["private_key"],
            "enable_mtls": True,
            "close_link_on_expiration": True,
        }
        config.insert_json5("transport/link/tls", json.dumps(link))
        if robot_id is not None:
            config.insert_json5("transport/link/protocols", json.dumps(["tls"]))
    if settings.usrpwd is not None:
        auth: dict[str, str] = {}
        if settings.usrpwd.users_file:
            auth["dictionary_file"] = str(Path(settings.usrpwd.users_file).expanduser())
        if settings.usrpwd.user:
            auth["user"] = settings.usrpwd.user
            auth["password"] = Path(settings.usrpwd.password_file).expanduser().read_text().strip()
        config.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    if robot_id is not None and settings.authentication != "open":
        config.insert_json5("access_control", json.dumps(robot_access_control(settings, robot_id)))
    return config


def open_session(settings: ZenohSettings, *, robot_id: str | None = None) -> zenoh.Session:
    """An open session; the caller must ``close()`` it (a process leaving one open with subscribers hangs).
    ``robot_id``: the daemon's session, with the access control its settings ask for."""
    missing = [str(p) for p in credential_files(settings) if not p.is_file()]
    if missing:
        raise ZenohError(
            f"the zenoh credentials are missing: {', '.join(missing)} (goatd keys creates the robot's and the "
            "operators'; README, Security)"
        )
    try:
        return zenoh.open(zenoh_config(settings, robot_id=robot_id))
    except zenoh.ZError as exc:
        raise ZenohError(
            f"cannot open a Zenoh session ({settings.mode}, listen {list(settings.listen)}, "
            f"connect {list(settings.connect)}): {exc}"
        ) from exc


def key(robot_id: str, suffix: str) -> str:
    """The key expression goat/<robot_id>/<suffix>."""
    return f"goat/{robot_id}/{suffix}"
