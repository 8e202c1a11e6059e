"""A seeded fuzzer for the ``gridmap`` command line (issue 7, section 8).

It mutates the bundled sample logs and a map gridmap built (byte-level damage,
structure-aware edits of CSV/JSON/YAML, rewritten headers of ``.npy``/PGM/PNG, odd
option values), runs ``python -m gridmap_cli`` on each case in a subprocess with a
memory limit and a timeout, and checks the contract of :mod:`tests.fuzz.contract`:
exit 0 with valid outputs, or one ``gridmap: error:`` line with exit 1 or 2; no
traceback, hang or kill; previous outputs untouched and no stray file.

Case ``i`` of seed ``s`` is generated from ``random.Random(f"{s}:{i}")`` alone, so
``python -m tests.fuzz --seed s --case i`` rebuilds and reruns it. Modules:
:mod:`~tests.fuzz.mutators` (bytes and binary headers), :mod:`~tests.fuzz.structured`
(CSV, JSON, YAML), :mod:`~tests.fuzz.corpus` (the starting inputs), :mod:`~tests.fuzz.cases`
(what one case runs), :mod:`~tests.fuzz.contract` (the verdict) and
:mod:`~tests.fuzz.runner` (subprocesses, parallel runs, the report).
"""
