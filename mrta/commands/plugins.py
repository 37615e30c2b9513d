"""``mrta plugins``: list the installed components (name, kind, package, version)."""

from __future__ import annotations

import argparse
import json

from mrta import plugins


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plugins", help="list installed plugins")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    reg = plugins.registry()
    rows = [
        {
            "name": e.name,
            "kind": e.kind,
            "package": e.package,
            "version": e.version,
            "plugin": e.plugin,
        }
        for e in reg.all()
    ]
    if args.json:
        print(json.dumps(rows))
        return 0
    widths = [max([len(h)] + [len(r[h]) for r in rows]) for h in ("name", "kind", "package")]
    print(f"{'name':<{widths[0]}}  {'kind':<{widths[1]}}  {'package':<{widths[2]}}  version")
    for r in rows:
        print(
            f"{r['name']:<{widths[0]}}  {r['kind']:<{widths[1]}}  {r['package']:<{widths[2]}}"
            f"  {r['version']}"
        )
    for name, why in sorted(reg.failed.items()):
        print(f"(plugin {name!r} failed to load: {why})")
    return 0
