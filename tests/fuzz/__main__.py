"""Long fuzz runs and reruns of single cases: ``python -m tests.fuzz --help``.

Run from the repository root (the cases test this checkout)::

    python -m tests.fuzz --seed 1 --cases 2000 --jobs 1      # a long run, then the report
    python -m tests.fuzz --seed 1 --case 417                 # rerun one case, keep its folder
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from tests.fuzz.corpus import prepare_corpus
from tests.fuzz.runner import MAX_JOBS, CaseResult, Limits, gridmap_command, report, run_cases


def main(argv: list[str] | None = None) -> int:
    """Run the cases the arguments ask for; exit 1 when any broke the contract."""
    parser = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--cases", type=int, default=2000, help="how many cases (from --first)")
    parser.add_argument("--first", type=int, default=0, help="index of the first case")
    parser.add_argument("--case", type=int, action="append",
                        help="rerun this case only (repeatable); its folder is kept")
    parser.add_argument("--jobs", type=int, default=1, choices=range(1, MAX_JOBS + 1))
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case")
    parser.add_argument("--memory-mb", type=int, default=1536, help="address space per case")
    parser.add_argument("--work", type=Path, default=None, help="folder for the corpus and cases")
    parser.add_argument("--keep", action="store_true", help="keep the folders of failing cases")
    parser.add_argument("--json", type=Path, default=None,
                        help="append every failure here as it happens (JSON Lines)")
    args = parser.parse_args(argv)

    work = args.work or Path(tempfile.mkdtemp(prefix="gridmap-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    limits = Limits(timeout=args.timeout, memory=args.memory_mb * 2**20)
    corpus = prepare_corpus(work / "corpus")
    indices = args.case or range(args.first, args.first + args.cases)
    keep = args.keep or bool(args.case)
    started = time.monotonic()
    done: list[CaseResult] = []

    def progress(result: CaseResult) -> None:
        done.append(result)
        if args.json and result.problems:
            with args.json.open("a") as handle:
                handle.write(json.dumps(_as_json(result)) + "\n")
        if args.case:
            _show_case(result, limits)
        elif len(done) % 50 == 0:
            failed = sum(1 for r in done if r.problems)
            print(f"fuzz: {len(done)} cases, {failed} failing, "
                  f"{time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)

    results = run_cases(args.seed, indices, corpus, work, jobs=args.jobs, limits=limits,
                        keep=keep, on_result=progress)
    print(report(results, limits, full=False))
    return 1 if any(result.problems for result in results) else 0


def _show_case(result: CaseResult, limits: Limits) -> None:
    """Everything about one rerun case: command, exit, stderr, verdict, folder."""
    outcome, case = result.outcome, result.case
    print(f"case {case.index} of seed {case.seed}: {case.label}")
    if result.folder:
        print(f"  {gridmap_command(case, result.folder, limits)}")
    print(f"  exit {outcome.returncode} after {outcome.seconds:.1f} s; stderr:")
    print("    " + outcome.stderr.decode(errors="replace")[-4000:].replace("\n", "\n    "))
    for problem in result.problems or []:
        print(f"  BROKEN: {problem.cause}: {problem.detail}")
    if not result.problems:
        print("  passed")


def _as_json(result: CaseResult) -> dict[str, object]:
    return {
        "seed": result.case.seed, "index": result.case.index, "label": result.case.label,
        "argv": result.case.argv, "returncode": result.outcome.returncode,
        "stderr": _ends(result.outcome.stderr.decode(errors="replace")),
        "problems": [{"cause": p.cause, "detail": p.detail} for p in result.problems],
        "rerun": result.rerun(),
    }


def _ends(text: str, size: int = 2000) -> str:
    """The start and the end of a long text (a traceback's header and its last frames)."""
    return text if len(text) <= 2 * size else f"{text[:size]}\n[...]\n{text[-size:]}"


if __name__ == "__main__":
    sys.exit(main())
