"""Reading configuration YAML with bounds, before anything is validated.

A YAML file can ask for far more than its size: an alias bomb (a few anchors referenced by
each other) expands to gigabytes, thousands of nesting levels exhaust the stack. helilab
refuses, naming the file, a document whose expanded tree has more than :data:`MAX_NODES` nodes
or is nested deeper than :data:`MAX_DEPTH`, and files larger than :data:`MAX_BYTES`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

#: bytes of one configuration file
MAX_BYTES = 16 * 1024 * 1024
#: nodes of the document once every alias is expanded
MAX_NODES = 1_000_000
#: nesting levels of mappings and lists
MAX_DEPTH = 64


def _check_tree(root: yaml.Node, source: str) -> None:
    """Count the expanded tree iteratively (aliases count once per use) and bound its depth."""
    count, stack = 0, [(root, 1)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise ConfigError(f"{source}: the document expands to more than {MAX_NODES:,} values (YAML aliases "
                              "referencing each other?); refused before validation")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{source}: nested more than {MAX_DEPTH} levels deep; refused before validation")
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                stack.append((key, depth + 1))
                stack.append((value, depth + 1))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, depth + 1) for item in node.value)


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that refuses deep nesting while composing (before recursion could overflow)."""

    def compose_node(self, parent, index):  # noqa: D401 - PyYAML hook
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_DEPTH:
                raise ConfigError(f"{self.name}: nested more than {MAX_DEPTH} levels deep; refused before validation")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def parse_yaml(text: str, source: str) -> Any:
    """Parse one YAML document with the bounds above; syntax errors name ``source`` and the line."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_BYTES:
        raise ConfigError(f"{source}: larger than {MAX_BYTES // (1024 * 1024)} MiB; not a configuration file")
    loader = None
    try:
        loader = _BoundedLoader(text)  # the reader checks the characters here (control characters refused)
        loader.name = source
        node = loader.get_single_node()
        if node is None:
            return None
        _check_tree(node, source)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{source}: not valid YAML{where}: {exc.problem or exc.context}") from None
    except yaml.reader.ReaderError as exc:
        raise ConfigError(f"{source}: not valid YAML (character {exc.position + 1}): {exc.reason} "
                          f"#x{exc.character:04x}" if isinstance(exc.character, int) else
                          f"{source}: not valid YAML: {exc.reason}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply; refused before validation") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml(path: str | Path, what: str) -> Any:
    """Read and parse a file; ``what`` names it in errors ("experiment file", "rig configuration")."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(f"{path}: {what} larger than {MAX_BYTES // (1024 * 1024)} MiB")
        text = path.read_text()
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: {what} is not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    return parse_yaml(text, str(path))
