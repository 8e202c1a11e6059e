"""Structure-aware edits of text inputs: CSV-like tables, JSON (Lines) and YAML.

Tables (CSV logs, trajectory CSVs, CARMEN lines) are edited as rows of fields; JSON and
YAML documents are parsed, one node is edited (dropped, duplicated, swapped, renamed,
replaced by an odd number, a wrong type, a long string or deep nesting) and the document
is written back. Values no serializer can write (a 5,000-digit integer, 100,000 nested
brackets, ``1e999``, a YAML tag) are spliced in as raw text through a placeholder.
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import yaml

from tests.fuzz.mutators import Mutation

NodePath = tuple[Any, ...]
"""Keys and indices from a document's root to one node."""

ODD_NUMBERS = (
    "1e308", "-1e308", "1.797e308", "1e309", "1e-320", "-0", "0", "-1", "1e19", "-1e19",
    "9223372036854775808", "4294967296", "1" + "0" * 5000, "0.1e-400", "1e+300", "3.5",
)
"""Numbers at and beyond the edges of float64 and int64 (as text, not all valid JSON)."""

TABLE_ODD_VALUES = (*ODD_NUMBERS, "nan", "inf", "-inf", "NaN", "abc", "", "0x1F", "1_0", " 1")
"""What a CSV or CARMEN field may be replaced with."""


@dataclass(frozen=True)
class Dialect:
    """How one document language writes odd values."""

    odd_numbers: tuple[str, ...]
    wrong_types: tuple[str, ...]
    dump: Callable[[Any], str]


JSON = Dialect(
    odd_numbers=(*ODD_NUMBERS, "NaN", "Infinity", "-Infinity", "nan"),
    wrong_types=('"abc"', "null", "true", "[]", "{}", "[1, 2]", '""', '{"a": 1}'),
    dump=lambda doc: json.dumps(doc),
)
YAML = Dialect(
    odd_numbers=(*ODD_NUMBERS, ".nan", ".inf", "-.inf", "0o777", "1_000", "0x10"),
    wrong_types=(
        "abc", "null", "~", "true", "[]", "{}", "'1.0'", "!!binary AAAA", "2001-12-14",
        "!!python/object/apply:os.system ['touch PWNED']", "!!python/name:os.system", "[1, [2]]",
    ),
    dump=lambda doc: yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=1 << 20),
)


class _Raw:
    """Raw text to splice into a serialized document in place of a placeholder string."""

    def __init__(self) -> None:
        self.texts: list[str] = []

    def __call__(self, text: str) -> str:
        self.texts.append(text)
        return f"@@RAW{len(self.texts) - 1}@@"

    def splice(self, dumped: str) -> str:
        for number, text in reversed(list(enumerate(self.texts))):  # later ones hold earlier
            marker = f"@@RAW{number}@@"
            for quoted in (f'"{marker}"', f"'{marker}'", marker):
                dumped = dumped.replace(quoted, text)
        return dumped


def _paths(doc: Any) -> list[NodePath]:
    """Every node's path, the root's (``()``) first."""
    found: list[NodePath] = []
    stack: list[tuple[NodePath, Any]] = [((), doc)]
    while stack:
        path, node = stack.pop()
        found.append(path)
        if isinstance(node, dict):
            stack.extend(((*path, key), value) for key, value in node.items())
        elif isinstance(node, list):
            stack.extend(((*path, i), value) for i, value in enumerate(node))
    return found


def _get(doc: Any, path: NodePath) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def edit_tree(rng: random.Random, doc: Any, dialect: Dialect, raw: _Raw) -> tuple[Any, str]:
    """Edit one random node of a parsed document; return the new document and a note."""
    paths = _paths(doc)
    depth = rng.randrange(1, max(len(p) for p in paths) + 1) if len(paths) > 1 else 0
    path = rng.choice([p for p in paths if len(p) == depth])  # shallow nodes as often as deep
    node = _get(doc, path)
    parent = _get(doc, path[:-1]) if path else None
    ops = ["drop", "duplicate", "number", "number", "type", "type", "long", "nest", "empty"]
    if isinstance(parent, dict):
        ops.append("rename")
    if parent is not None and len(parent) > 1:
        ops.append("swap")
    op = rng.choice(ops)
    replacement: Any = node
    if op == "number":
        replacement = raw(rng.choice(dialect.odd_numbers))
    elif op == "type":
        replacement = raw(rng.choice(dialect.wrong_types))
    elif op == "long":
        replacement = "x" * rng.choice((300, 100_000))
    elif op == "nest":
        depth = rng.choice((100, 1000, 100_000))
        replacement = raw("[" * depth + "]" * depth)
    elif op == "empty":
        replacement = type(node)() if isinstance(node, (dict, list, str)) else raw("[]")
    if not path:  # the root itself
        return replacement, f"{op}@root"
    key = path[-1]
    where = "/".join(str(part) for part in path)[-60:]
    if op == "drop":
        del parent[key]
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(key, node)
    elif op == "duplicate":  # a key written twice, the second time with an odd value
        items = [*parent.items(), (key, raw(rng.choice(dialect.odd_numbers)))]
        # JSON is a YAML flow mapping too; a repeated key is legal in neither but read by both
        text = ", ".join(f"{json.dumps(str(k))}: {json.dumps(v)}" for k, v in items)
        if len(path) == 1:
            return raw("{" + text + "}"), f"{op}@{where}"
        _get(doc, path[:-2])[path[-2]] = raw("{" + text + "}")
    elif op == "swap":
        keys = list(parent.keys()) if isinstance(parent, dict) else list(range(len(parent)))
        other = rng.choice([k for k in keys if k != key])
        parent[key], parent[other] = parent[other], parent[key]
    elif op == "rename":
        parent[rng.choice((str(key).upper(), str(key)[:-1], f"{key}_"))] = parent.pop(key)
    else:
        parent[key] = replacement
    return doc, f"{op}@{where}"


def _edit_times(rng: random.Random, doc: Any, dialect: Dialect, raw: _Raw,
                times: int) -> tuple[Any, list[str]]:
    notes = []
    for _ in range(times):
        doc, note = edit_tree(rng, doc, dialect, raw)
        notes.append(note)
    return doc, notes


def edit_json(rng: random.Random, data: bytes) -> Mutation:
    """Edit one to three nodes of a JSON document or of one JSON Lines record."""
    text = data.decode()
    raw = _Raw()
    lines = text.splitlines()
    if text.lstrip().startswith("["):  # a JSON array, written back one record per line
        doc, notes = _edit_times(rng, json.loads(text), JSON, raw, rng.choice((1, 1, 2, 3)))
        out = _dump_array(doc) if isinstance(doc, list) else json.dumps(doc)
    else:  # JSON Lines
        number = rng.randrange(len(lines))
        record, note = edit_tree(rng, json.loads(lines[number]), JSON, raw)
        lines[number] = json.dumps(record)
        notes = [f"line{number + 1}:{note}"]
        out = "\n".join(lines) + "\n"
    return raw.splice(out).encode(), "json_" + "+".join(notes)


def _dump_array(doc: list[Any]) -> str:
    return "[\n" + ",\n".join(json.dumps(item) for item in doc) + "\n]\n"


def edit_yaml(rng: random.Random, data: bytes) -> Mutation:
    """Edit a YAML document: a node of the parsed tree, or its text (syntax, tags, aliases)."""
    text = data.decode()
    if rng.random() < 0.35:
        return _edit_yaml_text(rng, text)
    raw = _Raw()
    doc, notes = _edit_times(rng, yaml.safe_load(text), YAML, raw, rng.choice((1, 1, 2)))
    return raw.splice(YAML.dump(doc)).encode(), "yaml_" + "+".join(notes)


_LAUGHS = "".join(
    f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9) if i else ', '.join(['lol'] * 9)}]\n"
    for i in range(9)
)


def _edit_yaml_text(rng: random.Random, text: str) -> Mutation:
    """YAML-only damage: a syntax error, a python tag, alias bombs, a duplicated key."""
    lines = text.splitlines()
    op = rng.choice(("syntax", "tag", "laughs", "recursive", "duplicate_key", "bom"))
    number = rng.randrange(len(lines))
    key = lines[number].split(":", 1)[0]
    if op == "syntax":
        pos = rng.randrange(len(text) + 1)
        return (text[:pos] + rng.choice(":[{]}\t\"'&*!%@`|>") + text[pos:]).encode(), \
            f"yaml_syntax@{pos}"
    if op == "tag":
        lines[number] = f"{key}: !!python/object/apply:os.system ['touch PWNED']"
    elif op == "laughs":
        lines = [*_LAUGHS.splitlines(), *lines]
        lines[9 + number] = f"{key}: *l8"
    elif op == "recursive":
        lines[number] = f"{key}: &loop [*loop]"
    elif op == "duplicate_key":
        lines.append(f"{key}: {rng.choice(YAML.odd_numbers + YAML.wrong_types)}")
    else:
        return b"\xef\xbb\xbf" + text.encode(), "yaml_bom"
    return ("\n".join(lines) + "\n").encode(), f"yaml_{op}@{key.strip()[:30]}"


def edit_table(rng: random.Random, data: bytes, sep: str = ",") -> Mutation:
    """Edit the rows and fields of a CSV (``sep=","``) or a CARMEN log (``sep=" "``)."""
    lines = data.decode().splitlines()
    body = [i for i, line in enumerate(lines) if line and not line.startswith("#")]
    notes = []
    for _ in range(rng.choice((1, 1, 2, 3))):
        op, pick = rng.choice(_TABLE_OPS), rng.choice(body)
        lines = op(rng, lines, body, pick, sep)
        body = [i for i, line in enumerate(lines) if line and not line.startswith("#")] or [0]
        notes.append(f"{op.__name__.strip('_')}@{pick + 1}")
    return ("\n".join(lines) + "\n").encode(), "table_" + "+".join(notes)


def _odd_field(rng: random.Random, lines: list[str], body: list[int], pick: int,
               sep: str) -> list[str]:
    fields = lines[pick].split(sep)
    fields[rng.randrange(len(fields))] = rng.choice(TABLE_ODD_VALUES)
    lines[pick] = sep.join(fields)
    return lines


def _odd_column(rng: random.Random, lines: list[str], body: list[int], pick: int,
                sep: str) -> list[str]:
    column = rng.randrange(len(lines[pick].split(sep)))
    value = rng.choice([v for v in TABLE_ODD_VALUES if len(v) < 100])  # the file stays small
    for i in body[1:]:
        fields = lines[i].split(sep)
        if column < len(fields):
            fields[column] = value
            lines[i] = sep.join(fields)
    return lines


def _column_edit(rng: random.Random, lines: list[str], body: list[int], pick: int,
                 sep: str) -> list[str]:
    """Drop, duplicate or swap one column, in every row or in the header only."""
    width = len(lines[body[0]].split(sep))
    a, b = rng.randrange(width), rng.randrange(width)
    kind = rng.choice(("drop", "duplicate", "swap"))
    rows = body[:1] if rng.random() < 0.4 else body
    for i in rows:
        fields = lines[i].split(sep)
        if max(a, b) >= len(fields):
            continue
        if kind == "drop":
            del fields[a]
        elif kind == "duplicate":
            fields.insert(a, fields[a])
        else:
            fields[a], fields[b] = fields[b], fields[a]
        lines[i] = sep.join(fields)
    return lines


def _rows_edit(rng: random.Random, lines: list[str], body: list[int], pick: int,
               sep: str) -> list[str]:
    """Drop, duplicate or reverse a run of rows (time running backwards)."""
    size = rng.choice((1, 10, 200, 5000))
    part = lines[pick:pick + size]
    kind = rng.choice(("drop", "duplicate", "reverse"))
    new = [] if kind == "drop" else part + part if kind == "duplicate" else part[::-1]
    return lines[:pick] + new + lines[pick + size:]


def _ragged(rng: random.Random, lines: list[str], body: list[int], pick: int,
            sep: str) -> list[str]:
    """A row with a field too many or too few, or a long field."""
    kind = rng.choice(("extra", "missing", "long"))
    if kind == "extra":
        lines[pick] += sep + "1"
    elif kind == "missing":
        lines[pick] = lines[pick].rsplit(sep, 1)[0]
    else:
        lines[pick] += "9" * rng.choice((300, 300_000))
    return lines


def _junk_line(rng: random.Random, lines: list[str], body: list[int], pick: int,
               sep: str) -> list[str]:
    """Insert a blank line, a NUL, an unbalanced quote or a stray header."""
    junk = rng.choice(("", "\x00", '"', sep * 5, lines[body[0]], "\ufeff" + lines[pick], "\r"))
    return [*lines[:pick], junk, *lines[pick:]]


_TABLE_OPS = (_odd_field, _odd_field, _odd_column, _column_edit, _rows_edit, _ragged,
              _junk_line)
