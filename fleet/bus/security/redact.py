"""Keeping secrets out of reprs, messages and logs (zenoh's own log included)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import zenoh


class Secret(str):
    """A secret string: its value for zenoh (``json.dumps``, ``str``), ``'***'`` as its ``repr``."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "'***'"


def redact(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``settings`` with every :class:`Secret` replaced by ``'***'`` (for messages and logs)."""
    return {k: ("***" if isinstance(v, Secret) else v) for k, v in settings.items()}


def safe_rust_log(spec: str | None, default: str = "error") -> str:
    """A zenoh log filter (``RUST_LOG`` syntax) that never logs the configuration.

    zenoh logs its configuration, passwords included, at DEBUG on ``zenoh::api::session``;
    this caps that target at WARN (ERROR or OFF when the global level is that strict; its INFO
    lines would also land on stdout, where commands print JSON) and leaves the rest of ``spec``
    (or ``default``) as it is.
    """
    spec = (spec or "").strip() or default
    kept = [d for d in spec.split(",") if d.strip() and not d.strip().startswith("zenoh::api::session")]
    levels = [d.strip().lower() for d in kept if "=" not in d]
    cap = levels[-1] if levels and levels[-1] in ("error", "off") else "warn"
    return ",".join(kept + [f"zenoh::api::session={cap}"])


def init_zenoh_log(default: str = "error") -> None:
    """Start zenoh's log like ``zenoh.init_log_from_env_or(default)``, with :func:`safe_rust_log`."""
    os.environ["RUST_LOG"] = safe_rust_log(os.environ.get("RUST_LOG"), default)
    zenoh.init_log_from_env_or(default)
