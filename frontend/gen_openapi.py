"""Write frontend/openapi.json: the console's part of the server's OpenAPI schema
(``/api/console/…``, ``/api/swarm/…`` for the formation panel, and ``GET /api/sim`` for the
simulation's state).

The console's TypeScript types (src/api.d.ts) are generated from it with
openapi-typescript (`npm run gen` runs both steps); tests/test_console_api.py fails
when the committed file and the server drift apart.
Usage: ../.venv/bin/python gen_openapi.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def console_schema() -> dict:
    from imflysim.api import create_app
    from imflysim.settings import Settings

    full = create_app(Settings(referee_port=0)).openapi()
    paths = {p: v for p, v in full["paths"].items() if p.startswith(("/api/console", "/api/swarm"))}
    paths["/api/sim"] = {"get": full["paths"]["/api/sim"]["get"]}
    schemas = full.get("components", {}).get("schemas", {})
    keep: set[str] = set()

    def walk(node) -> None:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/components/schemas/"):
                name = ref.rsplit("/", 1)[1]
                if name not in keep:
                    keep.add(name)
                    walk(schemas[name])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(paths)
    return {"openapi": full["openapi"], "info": full["info"], "paths": paths,
            "components": {"schemas": {k: schemas[k] for k in sorted(keep)}}}


def text() -> str:
    return json.dumps(console_schema(), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    (HERE / "openapi.json").write_text(text())
    print("wrote", HERE / "openapi.json", file=sys.stderr)
