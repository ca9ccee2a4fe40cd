"""``smartweldd certs DIR``: a private CA and one certificate per identity for the Zenoh API (mutual TLS).

    smartweldd certs /etc/smartweldd/certs --daemon-host cellpc.local --daemon-host 10.0.0.5 \\
        --operator op1 --viewer hall-screen

writes ``ca.pem``/``ca.key`` (kept when present, so later runs add identities to the same CA) and
``<name>.pem``/``<name>.key`` for the daemon (``smartweldd-daemon``, valid for the given host names and
addresses) and each identity, then prints the ``[zenoh.access]`` lines that give them their roles. Keep
``ca.key`` off the cell PC. The openssl lines it runs are in docs/security.md.

Exit codes: 0 written, 1 openssl missing or failed, 2 a name that cannot be a certificate common name.
"""

from __future__ import annotations

import argparse
import json

from smartweldd.adapters.certs import DAEMON_CN, Identity, make_set
from smartweldd.commands.arguments import certs_arguments as add_arguments  # noqa: F401  (the parser)


def run(args: argparse.Namespace) -> int:
    names = [*args.operator, *args.viewer, *args.stopper]
    idents = [Identity(DAEMON_CN, tuple(args.daemon_host)), *(Identity(n) for n in names)]
    paths = make_set(args.out, idents)
    for p in [args.out / "ca.pem", *paths]:
        print(f"wrote {p} (and its .key)" if p.name != "ca.pem" else f"CA: {p} (keep ca.key off the cell PC)")
    print("\n# in the daemon's config (config/daemon.toml):\n[zenoh.access]\nenabled = true")
    for key, vals in (("daemons", [DAEMON_CN]), ("operators", args.operator), ("viewers", args.viewer),
                      ("stoppers", args.stopper)):
        print(f"{key} = {json.dumps(vals)}")
    return 0
