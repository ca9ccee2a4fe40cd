"""Who may do what on a cell's keys: the roles of the Zenoh API and the ``access_control`` rules they become.

This is the one table the access control is built from (docs/security.md and docs/api.md render it). Zenoh
enforces the rules in the session that receives the message - the daemon's own router session, or a plant
router that the daemon and the HMIs join - so a denied message never reaches the daemon: a viewer's
``execute`` or a fake ``status`` is dropped before anything can act on it. The daemon's own operations are
local to its session and not subject to its own rules.

Roles (issue 12):

- ``daemon``: the only identity that may publish on the cell's keys, declare its queryables and hold its
  liveliness token (needed when the daemon joins a plant router as a client or peer);
- ``operator``: may call execute, home, discard, reprocess and set_pattern, and everything a viewer may;
- ``viewer``: may subscribe to status, movelist, path, progress and alive, and call get_status and
  get_movelist;
- every authenticated identity (the three above and ``stoppers``) may call abort: stopping must never need
  special rights.

Pure: builds a JSON-able dict, no Zenoh import.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from smartweldd.api.keys import ALIVE, CMD, TOPICS, check_prefix

ROLES: tuple[str, ...] = ("daemon", "operator", "viewer", "stopper")
#: commands that change the cell (operator only)
OPERATE_COMMANDS: tuple[str, ...] = ("execute", "home", "discard", "reprocess", "set_pattern")
#: commands that only read (viewer and operator)
READ_COMMANDS: tuple[str, ...] = ("get_status", "get_movelist")
#: commands every authenticated identity may call
STOP_COMMANDS: tuple[str, ...] = ("abort",)

#: what each role may do, for the docs: (role, verb, keys)
PERMISSIONS: tuple[tuple[str, str, str], ...] = (
    ("daemon", "put, declare queryable, hold liveliness token, reply", "`<prefix>/<cell>/**`"),
    ("operator", "query", ", ".join(f"`cmd/{c}`" for c in OPERATE_COMMANDS)),
    ("operator, viewer", "query", ", ".join(f"`cmd/{c}`" for c in READ_COMMANDS)),
    ("operator, viewer", "subscribe", ", ".join(f"`{t}`" for t in (*TOPICS, ALIVE))),
    ("every authenticated identity", "query", "`cmd/abort`"),
    ("anyone else (anonymous, unknown certificate or user)", "nothing", "default deny"),
)


@dataclass(frozen=True)
class RoleMembers:
    """The identities (user names or certificate common names) of each role."""

    daemons: tuple[str, ...] = ()
    operators: tuple[str, ...] = ()
    viewers: tuple[str, ...] = ()
    stoppers: tuple[str, ...] = ()

    def everyone(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for name in (*self.daemons, *self.operators, *self.viewers, *self.stoppers):
            seen[name] = None
        return tuple(seen)


def _rule(rule_id: str, messages: Sequence[str], flows: Sequence[str], keys: Iterable[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": list(messages), "flows": list(flows), "permission": "allow",
            "key_exprs": list(keys)}


def _subjects(role: str, names: Sequence[str]) -> list[dict[str, Any]]:
    # a subject with both lists means CN AND user name; either alone is what a role member has, so two
    # subjects per role: one matching certificates, one matching user names
    if not names:
        return []
    return [{"id": f"{role}_cn", "cert_common_names": list(names)},
            {"id": f"{role}_user", "usernames": list(names)}]


def access_control(members: RoleMembers, *, prefix: str, cell_id: str = "*",
                   abort_anyone: bool = False) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for one cell (``cell_id``) or every cell under ``prefix`` (``*``).

    Default deny; the rules allow, per role, exactly the table above. Ingress is what a remote session
    sends in; egress is what the router forwards to it (samples to a subscriber, replies to a querier).

    ``abort_anyone``: the listener admits authenticated sessions only (mutual TLS, or a user/password
    dictionary), so every session is an authenticated identity and may abort, including one with a valid
    certificate or password but no role. Otherwise only the listed identities may."""
    check_prefix(prefix)
    base = f"{prefix}/{cell_id}"
    topics = [f"{base}/{t}" for t in TOPICS]
    alive = f"{base}/{ALIVE}"

    def cmds(names: Sequence[str]) -> list[str]:
        return [f"{base}/{CMD}/{c}" for c in names]

    rules = [
        _rule("daemon_serves", ["put", "delete", "declare_queryable", "reply", "liveliness_token",
                                "declare_subscriber", "query", "liveliness_query",
                                "declare_liveliness_subscriber"], ["ingress", "egress"], [f"{base}/**"]),
        # a watcher declares subscribers (ingress) and receives the samples and liveliness tokens (egress)
        _rule("watch_subscribe", ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
              ["ingress"], [*topics, alive]),
        _rule("watch_receive", ["put", "delete", "liveliness_token", "reply"], ["egress"], [*topics, alive]),
        _rule("read_commands", ["query"], ["ingress"], cmds(READ_COMMANDS)),
        _rule("operate_commands", ["query"], ["ingress"], cmds(OPERATE_COMMANDS)),
        _rule("stop_commands", ["query"], ["ingress"], cmds(STOP_COMMANDS)),
        # the daemon's answers go back to whoever may ask (the query rules above decide who that is)
        _rule("command_replies", ["reply"], ["egress"], [f"{base}/{CMD}/*"]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def grant(role: str, names: Sequence[str], rule_ids: list[str]) -> None:
        subs = _subjects(role, names)
        if subs:
            subjects.extend(subs)
            policies.append({"id": f"{role}_policy", "rules": rule_ids, "subjects": [s["id"] for s in subs]})

    grant("daemon", members.daemons, ["daemon_serves"])
    grant("operator", members.operators,
          ["watch_subscribe", "watch_receive", "read_commands", "operate_commands", "command_replies"])
    grant("viewer", members.viewers, ["watch_subscribe", "watch_receive", "read_commands", "command_replies"])
    if abort_anyone:
        # an empty subject is Zenoh's wildcard: every session that passed authentication
        subjects.append({"id": "authenticated_any"})
        policies.append({"id": "authenticated_policy", "rules": ["stop_commands", "command_replies"],
                         "subjects": ["authenticated_any"]})
    else:
        grant("authenticated", members.everyone(), ["stop_commands", "command_replies"])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def role_of(members: RoleMembers, identity: str | None) -> str | None:
    """The strongest role of an identity (``daemon`` > ``operator`` > ``viewer`` > ``stopper``), else None."""
    if identity is None:
        return None
    for role, names in (("daemon", members.daemons), ("operator", members.operators),
                        ("viewer", members.viewers), ("stopper", members.stoppers)):
        if identity in names:
            return role
    return None
