"""YAML that cannot hang or blow the stack, and reprs of user values that stay short.

``load_yaml`` is ``yaml.safe_load`` with two limits checked while the document is composed,
before any Python object is built: nesting depth (5,000 ``[`` used to end in RecursionError)
and the number of nodes the document holds once its aliases are expanded (a "billion laughs"
document is tiny as YAML but exponential for anything that walks it, such as a repr in an
error message). Any failure is a ``YamlError`` (a ``ValueError``) with a one-line message.

``short_repr`` quotes a value in an error message with bounded depth and length.
"""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import Any

from cloud2grid.core.errors import ConfigError

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "MAX_NODES",
    "YamlError",
    "load_yaml",
    "load_yaml_file",
    "read_text_file",
    "short_repr",
]

#: deepest nesting of sequences / mappings accepted
MAX_DEPTH = 100
#: most nodes a document may hold with its aliases expanded
MAX_NODES = 1_000_000
#: largest YAML / text file read (configs, map yaml, camera_info)
MAX_BYTES = 16 << 20

_repr = reprlib.Repr()
_repr.maxlevel = 3
_repr.maxlist = _repr.maxtuple = _repr.maxdict = _repr.maxset = 8
_repr.maxstring = _repr.maxother = 80


def short_repr(value: object) -> str:
    """``repr(value)`` cut to a few levels and elements (safe for deep or alias-bomb values)."""
    try:
        return _repr.repr(value)
    except Exception:  # a value whose __repr__ fails
        return f"<{type(value).__name__}>"


class YamlError(ValueError):
    """The text is not YAML cloud2grid accepts (syntax error, too deep, too large)."""


def _loader() -> type:
    import yaml

    class LimitedLoader(yaml.SafeLoader):
        def __init__(self, stream: str) -> None:
            super().__init__(stream)
            self._c2g_depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            self._c2g_depth += 1
            if self._c2g_depth > MAX_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
                raise YamlError(f"YAML nested deeper than {MAX_DEPTH} levels (line {mark.line + 1})")
            try:
                return super().compose_node(parent, index)
            finally:
                self._c2g_depth -= 1

    return LimitedLoader


def _expanded_size(root: Any) -> int:
    """Nodes in the document with aliases expanded, counted without expanding (memoised)."""
    import yaml

    sizes: dict[int, int] = {}
    order: list[Any] = []
    stack = [root]
    seen: set[int] = set()
    while stack:  # post-order without recursion
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        order.append(node)
        if isinstance(node, yaml.SequenceNode):
            stack.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                stack.extend((k, v))
    for node in reversed(order):
        if isinstance(node, yaml.SequenceNode):
            total = 1 + sum(sizes.get(id(c), 1) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            total = 1 + sum(sizes.get(id(k), 1) + sizes.get(id(v), 1) for k, v in node.value)
        else:
            total = 1
        sizes[id(node)] = min(total, MAX_NODES + 1)
    return sizes.get(id(root), 1)


def read_text_file(path: Any, max_bytes: int = MAX_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` (never blocks on a FIFO or device).

    Raises:
        FileNotFoundError: no such file.
        IsADirectoryError / OSError: not a regular file (directory, FIFO, device, socket), or unreadable.
        YamlError: larger than ``max_bytes``.
        UnicodeDecodeError: not UTF-8.
    """
    import os
    import stat

    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file (a FIFO, device or socket)"
        raise IsADirectoryError(f"{path} is {kind}")
    if st.st_size > max_bytes:
        raise YamlError(f"file is {st.st_size:,} bytes; files over {max_bytes:,} bytes are refused")
    with open(path, "rb") as fh:
        raw = fh.read(max_bytes + 1)
    if len(raw) > max_bytes:
        raise YamlError(f"file grew past {max_bytes:,} bytes while being read")
    return raw.decode("utf-8")


def load_yaml(text: str) -> Any:
    """Parse one YAML document safely (see the module docstring); None for an empty document.

    Raises:
        YamlError: invalid YAML, nesting deeper than ``MAX_DEPTH`` or more than ``MAX_NODES``
            nodes once aliases are expanded.
    """
    import yaml

    try:
        loader = _loader()(text)  # the reader rejects control characters right here
    except yaml.YAMLError as exc:
        raise YamlError(" ".join(str(exc).split())) from None
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        size = _expanded_size(node)
        if size > MAX_NODES:
            raise YamlError(f"YAML document expands to more than {MAX_NODES:,} nodes through its aliases")
        return loader.construct_document(node)
    except YamlError:
        raise
    except RecursionError:
        raise YamlError(f"YAML nested too deeply (more than {MAX_DEPTH} levels)") from None
    except yaml.YAMLError as exc:
        raise YamlError(" ".join(str(exc).split())) from None
    except (ValueError, TypeError, OverflowError) as exc:  # constructors (e.g. a bad !!binary, a huge date)
        raise YamlError(f"{type(exc).__name__}: {exc}") from None
    finally:
        loader.dispose()


def load_yaml_file(path: Path, what: str) -> Any:
    """The YAML document of a user's file (None for an empty one), every problem a ConfigError
    naming the file and ``what`` it is (``"config file"``, ``"camera file"``)."""
    try:
        return load_yaml(read_text_file(path))
    except FileNotFoundError:
        raise ConfigError(f"{what} not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {what}: {exc}", path) from None
    except YamlError as exc:
        raise ConfigError(f"invalid YAML: {exc}", path) from None
