"""Dask imported for a parallel build, its configuration files read by libyaml.

Importing ``dask`` and ``distributed`` reads their default settings (``dask.yaml``,
``distributed.yaml``: 1,400 lines) with ``yaml.safe_load``, PyYAML's parser written in
Python: 50-80 ms of the 0.35-0.45 s of CPU the import takes in a build's process (the
workers, forked from it, inherit the modules). PyYAML's libyaml parser (``CSafeLoader``,
the same safe constructor and resolver, so the same values) reads them in a few
milliseconds; :func:`import_distributed` lends ``yaml.safe_load`` to it while Dask is
imported, and gives the original back after.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any


def import_distributed() -> ModuleType:
    """``distributed`` (and ``dask``), imported now if not yet.

    Raises:
        ImportError: Dask is not installed.
    """
    imported = sys.modules.get("distributed")
    if imported is not None:
        return imported
    import yaml

    loader = getattr(yaml, "CSafeLoader", None)  # None: PyYAML built without libyaml
    if loader is None or "dask" in sys.modules:
        import distributed

        return distributed
    safe_load = yaml.safe_load

    def libyaml_safe_load(stream: Any) -> Any:
        return yaml.load(stream, Loader=loader)  # CSafeLoader: the safe constructor

    yaml.safe_load = libyaml_safe_load
    try:
        import dask  # noqa: F401  (reads dask.yaml)
        import distributed  # reads distributed.yaml
    finally:
        yaml.safe_load = safe_load
    return distributed
