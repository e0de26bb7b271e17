"""``fleet schema``: the JSON schema of helilab's configuration files, generated from the typed models."""

from __future__ import annotations

import argparse
import json

KINDS = ("experiment", "rig", "security")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "schema", help="print the JSON schema of experiment files, rig configurations or lab security files (for editors)",
        description="Print the JSON schema (draft 2020-12) generated from helilab's typed configuration models, "
        "e.g. for an editor's YAML language server: fleet schema experiment > experiment.schema.json, then "
        "'# yaml-language-server: $schema=experiment.schema.json' at the top of an experiment file. The schema "
        "checks structure, types and ranges; fleet itself also checks names against the vehicle models.")
    p.add_argument("kind", choices=KINDS, help="experiment: experiment files; rig: --rig-config files; security: lab security files (--security)")
    p.set_defaults(handler=run)


def schema(kind: str) -> dict:
    """The JSON schema of one configuration kind."""
    if kind == "experiment":
        from ..config.experiment import ExperimentFile as model
    elif kind == "rig":
        from ..config.rig import RigConfigFile as model
    else:
        from ..bus.security.spec import SecurityFile as model
    out = model.model_json_schema()
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return out


def run(args: argparse.Namespace) -> int:
    print(json.dumps(schema(args.kind), indent=2))
    return 0
