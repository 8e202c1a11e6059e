"""Dask imported with its configuration read by libyaml: the same settings, less CPU."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

_IMPORT = """
import json, sys
import yaml
safe_load = yaml.safe_load
parsed_in_python = []
real_init = yaml.SafeLoader.__init__
def counting(self, stream):
    parsed_in_python.append(1)
    real_init(self, stream)
yaml.SafeLoader.__init__ = counting
if sys.argv[1] == "libyaml":
    from gridmap_cli.mapping.dask_import import import_distributed
    import_distributed()
else:
    import distributed
import dask
print(json.dumps({"config": dask.config.config, "python_parses": len(parsed_in_python),
                  "safe_load_back": yaml.safe_load is safe_load}, default=str))
"""


def _imported(how: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _IMPORT, how], capture_output=True,
                         text=True, timeout=120, cwd=ROOT, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_dask_s_settings_are_read_by_libyaml_and_come_out_the_same() -> None:
    pytest.importorskip("distributed")
    plain, libyaml = _imported("plain"), _imported("libyaml")
    assert plain["python_parses"] >= 2  # dask.yaml and distributed.yaml, at least
    assert libyaml["python_parses"] == 0 and libyaml["safe_load_back"]
    assert libyaml["config"] == plain["config"]
    assert libyaml["config"]["distributed"]["scheduler"]["worker-ttl"] == "5 minutes"


def test_without_dask_the_import_fails_as_an_import(monkeypatch) -> None:
    from gridmap_cli.mapping.dask_import import import_distributed

    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError):
        import_distributed()
