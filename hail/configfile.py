"""Reading a configuration file with bounded work: size, nesting, alias expansion and integer
length are limited, and duplicate keys are refused, so a hostile file costs little and every
problem is one ``ConfigError`` line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

MAX_BYTES = 1_000_000  # a configuration is a few kB; anything past 1 MB is refused unread
MAX_DEPTH = 64  # nesting of mappings and lists
MAX_NODES = 100_000  # values after expanding aliases (an alias bomb expands exponentially)
MAX_INT_DIGITS = 100  # longer integers are refused (Python refuses past 4,300 digits anyway)


class _Refused(yaml.YAMLError):
    def __init__(self, problem: str, mark=None):
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else f"{text[:limit - 3]}..."


class _Loader(yaml.SafeLoader):
    """``SafeLoader`` with the limits above and duplicate keys refused."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise _Refused(f"duplicate key '{_short(str(key))}' (first at line {seen[key]})",
                                       key_node.start_mark)
                    seen[key] = line
                except TypeError:
                    continue  # an unhashable key: the constructor reports it
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node):
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INT_DIGITS:
            raise _Refused(f"an integer of {digits} digits (at most {MAX_INT_DIGITS})", node.start_mark)
        return super().construct_yaml_int(node)


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)


def _expanded_size(root) -> int:
    """How many values the document holds once every alias is expanded (memoised: linear in the file)."""
    sizes: dict[int, int] = {}
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in sizes:
            continue
        kids = [n for pair in node.value for n in pair] if isinstance(node, yaml.MappingNode) else \
            node.value if isinstance(node, yaml.SequenceNode) else []
        if children_done or not kids:
            sizes[id(node)] = min(1 + sum(sizes.get(id(k), 0) for k in kids), MAX_NODES + 1)
        else:
            stack.append((node, True))
            stack.extend((k, False) for k in kids if id(k) not in sizes)
    return sizes[id(root)]


def read_bytes(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)  # bounded: /dev/zero and huge files are not read to the end
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise ConfigError("", f"cannot read {_short(str(path), 200)}: {getattr(exc, 'strerror', None) or exc}") from None
    if len(raw) > MAX_BYTES:
        raise ConfigError("", f"{_short(str(path), 200)} is larger than {MAX_BYTES:,} bytes (a configuration is a few kB)")
    return raw


def parse_yaml(raw: bytes, name: str = "the configuration") -> Any:
    """The YAML document in ``raw`` (UTF-8), within the limits; ``ConfigError`` otherwise."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError("", f"{name} is not UTF-8 text (byte {exc.start} is {raw[exc.start]:#04x})") from None
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node) > MAX_NODES:
            raise _Refused(f"expands to more than {MAX_NODES:,} values (aliases repeat too much)", node.start_mark)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or exc
        raise ConfigError("", f"{name} is not valid YAML{where}: {_short(str(problem), 200)}") from None
    except RecursionError:  # a structure nested in a way the depth bound does not see
        raise ConfigError("", f"{name} is nested too deeply") from None
    finally:
        loader.dispose()


def read(path: str | Path) -> Any:
    p = Path(path)
    return parse_yaml(read_bytes(p), str(p))
