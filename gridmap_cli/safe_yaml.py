"""YAML read safely, with every way a document can be bad as one line naming the file.

Map descriptors and rosbag2 ``metadata.yaml`` are read the same way: ``yaml.safe_load``
(no Python objects), and syntax errors, nesting beyond the parser's recursion limit and
integers beyond Python's digit limit all become an :class:`~gridmap_cli.errors.InputError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gridmap_cli.errors import InputError, excerpt


def load_yaml(path: Path, text: str) -> Any:
    """The document of ``text`` (read from ``path``, which the messages name).

    Raises:
        InputError: not valid YAML, nested too deeply, or a value Python cannot hold.
    """
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f": line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise InputError(f"{path}{where}: not valid YAML: {excerpt(str(problem))}") from None
    except RecursionError:
        raise InputError(f"{path}: not valid YAML here: nested too deeply") from None
    except ValueError as err:  # e.g. an integer over Python's 4300-digit limit
        raise InputError(f"{path}: not valid YAML here: {excerpt(str(err))}") from None
