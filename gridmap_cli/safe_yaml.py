"""YAML read safely, with every way a document can be bad as one line naming the file.

Map descriptors and rosbag2 ``metadata.yaml`` are read the same way, before any library
sees them: ``yaml.safe_load`` rules (no Python objects), and syntax errors, nesting beyond
the parser's recursion limit, integers beyond Python's digit limit and aliases that expand
the document beyond :data:`MAX_ALIAS_VALUES` values (a "billion laughs" bomb: 1 KB of nine
levels of nine aliases is 387 million values to anything that walks it, a ``repr`` in an
error message or a library's copy) all become an :class:`~gridmap_cli.errors.InputError`.
The aliases are counted on the parsed node graph, where each anchor is one node however
often it is referred to, so the check costs what the file's size does. A file is read only
up to :data:`MAX_YAML_BYTES` (:func:`read_yaml_text`): a mistaken multi-gigabyte file or a
device such as ``/dev/zero`` named as a map YAML is refused, not read into memory.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridmap_cli.errors import InputError, excerpt

if TYPE_CHECKING:  # yaml itself is imported when a document is read
    from yaml import Node

MAX_ALIAS_VALUES = 100_000
"""Values aliases may add to a document when copied out (map YAMLs and rosbag2 metadata
use none; a bomb adds millions)."""

MAX_YAML_BYTES = 64 * 2**20
"""Largest YAML file read: a map YAML is a few hundred bytes, and the ``metadata.yaml`` of a
rosbag2 bag split into ten thousand files a few MiB."""


def read_yaml_text(path: Path) -> str:
    """The text of the YAML file ``path``, of at most :data:`MAX_YAML_BYTES` bytes.

    No more than one byte past the limit is read, so a huge file or an endless device costs
    nothing. The callers word the errors of opening and decoding, as they did for
    :meth:`Path.read_text`.

    Raises:
        OSError: the file cannot be opened or read.
        UnicodeDecodeError: it is not UTF-8.
        InputError: it is larger than :data:`MAX_YAML_BYTES`.
    """
    with path.open("rb") as stream:
        data = stream.read(MAX_YAML_BYTES + 1)
    if len(data) > MAX_YAML_BYTES:
        raise InputError(f"{path}: refused: larger than the {MAX_YAML_BYTES // 2**20} MiB "
                         "gridmap reads of a YAML file (is it the right file?)")
    return data.decode("utf-8")


def load_yaml(path: Path, text: str, where: str = "") -> Any:
    """The document of ``text`` (read from ``path``, which the messages name).

    Args:
        path: the file, for the messages.
        text: the YAML text.
        where: the key whose value ``text`` is, when it is YAML inside a YAML string.

    Raises:
        InputError: not valid YAML, nested too deeply, a value Python cannot hold, or
            aliases that expand to more than :data:`MAX_ALIAS_VALUES` values.
    """
    import yaml

    at = f"{path}: {where}" if where else str(path)
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_aliases(at, node)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f": line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise InputError(f"{at}{line}: not valid YAML: {excerpt(str(problem))}") from None
    except RecursionError:
        raise InputError(f"{at}: not valid YAML here: nested too deeply") from None
    except InputError:
        raise
    except ValueError as err:  # e.g. an integer over Python's 4300-digit limit
        raise InputError(f"{at}: not valid YAML here: {excerpt(str(err))}") from None
    finally:
        loader.dispose()


def _children(node: Node) -> list[Node]:
    import yaml

    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return []


def _check_aliases(at: str, root: Node) -> None:
    """Refuse a node graph whose aliases, copied out, add over :data:`MAX_ALIAS_VALUES` values.

    Each node's expanded size is computed once (post-order, without recursion), so a bomb
    costs its few dozen nodes; an anchor that contains an alias to itself is refused too.
    """
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[Node, bool]] = [(root, False)]
    first_big: Node | None = None
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            open_nodes.discard(key)
            sizes[key] = 1 + sum(sizes[id(child)] for child in _children(node))
            if first_big is None and sizes[key] > MAX_ALIAS_VALUES:
                first_big = node
            continue
        if key in sizes:
            continue
        if key in open_nodes:
            raise InputError(f"{at}: line {node.start_mark.line + 1}: not valid YAML here: "
                             "an alias refers to the value that contains it")
        open_nodes.add(key)
        stack.append((node, True))
        stack.extend((child, False) for child in _children(node) if id(child) not in sizes)
    added = sizes[id(root)] - len(sizes)
    if added > MAX_ALIAS_VALUES:
        line = f": line {first_big.start_mark.line + 1}" if first_big is not None else ""
        raise InputError(
            f"{at}{line}: refused: its aliases expand the document by {added:,} values, "
            f"over the {MAX_ALIAS_VALUES:,} gridmap reads (a YAML alias bomb?)"
        )
