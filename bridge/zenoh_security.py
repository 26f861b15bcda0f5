"""Security of the Zenoh data plane, with Zenoh's own mechanisms (docs/dataplane.md).

- **TLS / mTLS**: `tls/host:port` endpoints; the router presents `certificate`, clients check
  it against `root_ca_certificate`; with `mtls` the router also demands a client certificate
  signed by that CA.
- **User/password** (Zenoh's `usrpwd`): the router checks every client against a credentials
  file, Zenoh's dictionary format, one `user:password` a line; a client presents the line of
  the identity it opens a session as. A session without valid credentials is refused.
- **Access control** (Zenoh's ACL, on the router, by username): deny by default, then

  | identity | may publish | may subscribe to |
  |---|---|---|
  | `boat-<n>` | `usv/<fleet>/<n>/**` (its own state, tracks, detections, token) | boats' state, detections, tracks, tokens |
  | `station` | nothing | as a boat |
  | `sim` (the simulation's own sessions) | every boat's keys, `usv/<fleet>/sim/truth`, `usv/<fleet>/clock/ack/*` | everything of the fleet |
  | `coordinator` | `usv/<fleet>/clock/go` | `usv/<fleet>/clock/ack/*` |

  so ground truth reaches only the simulation's sessions, a boat cannot speak for another
  boat, and only the coordinator announces clock ticks. The embedded router's own session
  (the boats side and coordinator of a run, in the router's process) is inside the router
  and not subject to the rules.

With `auth: auto` the embedded router gets fresh random credentials for every identity, in a
file only this user can read (`secrets`, not the scenario's seed: a password derived from a
public seed is no password); a session that connects to an external router then needs
`credentials_file`.
"""

from __future__ import annotations

import json
import os
import secrets
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

SIM = "sim"
COORDINATOR = "coordinator"
STATION = "station"
#: Boat identities the generated credentials and rules cover: a mission's sysids.
MAX_BOAT_IDENTITIES = 255
_BOAT_STREAMS = ("state", "detections", "tracks")
_PUBLISH = ["put", "delete", "liveliness_token"]
_DECLARE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]


_BOAT_PREFIX = "boat-"


def boat_identity(sysid: int) -> str:
    return f"{_BOAT_PREFIX}{sysid}"


def reads_boat_keys_only(identity: str) -> bool:
    """Whether `identity` may read the boats' keys and nothing else (a boat, the station):
    such sessions may share what they read (`bridge.dataplane.SharedReads`)."""
    return identity == STATION or identity.startswith(_BOAT_PREFIX)


def _readable(path: str, what: str) -> str:
    if not path:
        return path
    if not Path(path).is_file():
        raise ValueError(f"{what}: no such file {path!r}")
    return path


@dataclass(frozen=True)
class TlsConfig:
    """TLS of `tls/` endpoints (PEM files). The router presents `certificate`; a client
    presents it only with `mtls` (then it is the client's own certificate)."""

    root_ca_certificate: str
    certificate: str = ""
    private_key: str = ""
    #: The router demands a client certificate signed by `root_ca_certificate`.
    mtls: bool = False

    def __post_init__(self) -> None:
        _readable(self.root_ca_certificate, "root_ca_certificate")
        _readable(self.certificate, "certificate")
        _readable(self.private_key, "private_key")
        if bool(self.certificate) != bool(self.private_key):
            raise ValueError("tls: certificate and private_key go together")


@dataclass(frozen=True)
class SecurityConfig:
    """The `dataplane.zenoh.security` section.

    `auth`: `auto` generates credentials for the embedded router (none for an external one);
    `file` reads `credentials_file`; `off` sends none. `access_control` puts the rules above
    on the embedded router (it needs user/password: the rules name users)."""

    auth: Literal["auto", "file", "off"] = "auto"
    credentials_file: str = ""
    access_control: bool = True
    tls: TlsConfig | None = None

    def __post_init__(self) -> None:
        if self.auth == "file":
            if not self.credentials_file:
                raise ValueError("auth: file needs credentials_file")
            read_credentials(self.credentials_file)
        elif self.credentials_file:
            raise ValueError(f"credentials_file is read only with auth: file (auth is {self.auth})")
        if self.access_control and self.auth == "off":
            raise ValueError("access_control names users: it needs auth (auto or file), or access_control: false")


def read_credentials(path: str) -> dict[str, str]:
    """user -> password from a Zenoh usrpwd dictionary file; ValueError naming the line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"credentials_file {path!r}: cannot read: {exc}") from None
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ValueError(f"credentials_file {path!r} line {n}: expected user:password")
        out[user] = password
    return out


def generate_credentials(directory: str | None = None) -> str:
    """A fresh credentials file for every identity (random 128-bit passwords), readable by
    this user only; returns its path."""
    where = Path(directory or tempfile.mkdtemp(prefix="usv-swarm-zenoh-"))
    names = [SIM, COORDINATOR, STATION, *(boat_identity(s) for s in range(1, MAX_BOAT_IDENTITIES + 1))]
    path = where / "credentials"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.writelines(f"{name}:{secrets.token_hex(16)}\n" for name in names)
    return str(path)


def _rule(rule_id: str, keys: list[str], publish: bool) -> list[dict]:
    """Publishing: the identity's puts and tokens may come in. Subscribing: its declarations
    may come in, and the matching samples, tokens and replies may go out to it. (Each flow
    is its own rule: a subscriber's right to receive a key must not let it put on it.)"""
    def allow(suffix, messages, flow):
        return {"id": f"{rule_id}-{suffix}", "permission": "allow", "key_exprs": keys, "messages": messages,
                "flows": [flow]}
    if publish:
        return [allow("in", _PUBLISH, "ingress")]
    return [allow("in", _DECLARE, "ingress"), allow("out", _PUBLISH + ["reply"], "egress")]


def _ids(rules: list[dict], prefix: str) -> list[str]:
    return [r["id"] for r in rules if r["id"].startswith(prefix + "-")]


def _sees_subscribers(rule_id: str, root: str) -> dict:
    """Subscriptions declared anywhere in the fleet are told to every session, so its
    publishers see their subscribers (`wait_matched`); Zenoh matches a declaration against a
    rule only if the rule's key expression includes it, so this is the whole fleet's tree.
    It reveals which keys are subscribed to, never a sample."""
    return {"id": rule_id, "permission": "allow", "key_exprs": [f"{root}/**"], "messages": ["declare_subscriber"],
            "flows": ["egress"]}


def access_control(fleet: str) -> dict:
    """Zenoh's `access_control` config for `fleet` (the table in the module docstring)."""
    root = f"usv/{fleet}"
    boat_keys = [f"{root}/*/{s}" for s in _BOAT_STREAMS] + [f"{root}/*/alive"]
    clock_go, clock_ack = f"{root}/clock/go", f"{root}/clock/ack/*"
    rules = [
        _sees_subscribers("sees", root),
        *_rule("boats-read", boat_keys, publish=False),
        *_rule("sim-publish", [*boat_keys, f"{root}/sim/truth", clock_ack], publish=True),
        *_rule("sim-read", [f"{root}/**"], publish=False),
        *_rule("coordinator-publish", [clock_go], publish=True),
        *_rule("coordinator-read", [clock_ack], publish=False),
    ]
    boats_read = _ids(rules, "boats-read")
    subjects = [{"id": name, "usernames": [name]} for name in (SIM, COORDINATOR, STATION)]
    policies = [
        {"id": SIM, "rules": [*_ids(rules, "sim-publish"), *_ids(rules, "sim-read"), "sees"], "subjects": [SIM]},
        {"id": COORDINATOR, "rules": [*_ids(rules, "coordinator-publish"), *_ids(rules, "coordinator-read"), "sees"],
         "subjects": [COORDINATOR]},
        {"id": STATION, "rules": [*boats_read, "sees"], "subjects": [STATION]},
    ]
    for s in range(1, MAX_BOAT_IDENTITIES + 1):
        name = boat_identity(s)
        own = _rule(f"{name}-publish", [f"{root}/{s}/{stream}" for stream in (*_BOAT_STREAMS, "alive")],
                    publish=True)
        rules += own
        subjects.append({"id": name, "usernames": [name]})
        policies.append({"id": name, "rules": [r["id"] for r in own] + [*boats_read, "sees"], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_settings(sec: SecurityConfig, fleet: str, credentials_file: str | None) -> dict[str, str]:
    """Zenoh config entries (path -> JSON) for the embedded router."""
    out = {}
    if sec.tls is not None:
        out.update(_tls(sec.tls, "listen"))
    if credentials_file:
        out["transport/auth/usrpwd/dictionary_file"] = json.dumps(credentials_file)
    if sec.access_control and credentials_file:
        out["access_control"] = json.dumps(access_control(fleet))
    return out


def client_settings(sec: SecurityConfig, identity: str, credentials: dict[str, str] | None) -> dict[str, str]:
    """Zenoh config entries for a client or peer session opened as `identity`."""
    out = {}
    if sec.tls is not None:
        out.update(_tls(sec.tls, "connect"))
    if credentials is not None:
        if identity not in credentials:
            raise ValueError(f"the credentials file has no password for {identity!r}")
        out["transport/auth/usrpwd/user"] = json.dumps(identity)
        out["transport/auth/usrpwd/password"] = json.dumps(credentials[identity])
    return out


def _tls(tls: TlsConfig, side: Literal["listen", "connect"]) -> dict[str, str]:
    out = {"transport/link/tls/root_ca_certificate": json.dumps(tls.root_ca_certificate)}
    if tls.certificate and (side == "listen" or tls.mtls):
        out[f"transport/link/tls/{side}_certificate"] = json.dumps(tls.certificate)
        out[f"transport/link/tls/{side}_private_key"] = json.dumps(tls.private_key)
    if tls.mtls:
        out["transport/link/tls/enable_mtls"] = "true"
    return out
