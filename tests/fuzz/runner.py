"""Running cases: one subprocess each, memory-capped and timed, at most two at a time.

:func:`run_cases` generates, runs and checks cases; :func:`report` groups the failures
by cause and gives one command per cause that rebuilds and reruns its first case.
"""

from __future__ import annotations

import os
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from tests.fuzz.cases import Case, make_case
from tests.fuzz.contract import Outcome, Problem, check, snapshot
from tests.fuzz.corpus import REPO, Corpus, gridmap_env

MAX_JOBS = 2
"""Cases running at once, at most (the machines this runs on have two cores)."""


@dataclass(frozen=True)
class Limits:
    """What one case may take: wall time (s) and address space (bytes)."""

    timeout: float = 60.0
    memory: int = 1536 * 2**20


@dataclass
class CaseResult:
    """A case, what it did and what it broke."""

    case: Case
    outcome: Outcome
    problems: list[Problem] = field(default_factory=list)
    folder: Path | None = None

    def rerun(self) -> str:
        """The command that rebuilds this case from its seed and runs it again."""
        return (f"cd {shlex.quote(str(REPO))} && python -m tests.fuzz "
                f"--seed {self.case.seed} --case {self.case.index}")


def gridmap_command(case: Case, folder: Path, limits: Limits) -> str:
    """The shell command that runs the case by hand in its (kept) folder."""
    stdin = f" < {shlex.quote(case.stdin)}" if case.stdin else " < /dev/null"
    run = shlex.join([sys.executable, "-m", "gridmap_cli", *case.argv])
    return (f"cd {shlex.quote(str(folder))} && (ulimit -v {limits.memory // 1024}; "
            f"PYTHONPATH={shlex.quote(str(REPO))} timeout {limits.timeout:g} {run}{stdin})")


def run_one(case: Case, folder: Path, limits: Limits) -> Outcome:
    """Run the case's command in its folder; kill its process group at the timeout."""

    def cap_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limits.memory, limits.memory))

    before = snapshot(folder)
    stdin = open(folder / case.stdin, "rb") if case.stdin else subprocess.DEVNULL  # noqa: SIM115
    start = time.monotonic()
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "gridmap_cli", *case.argv], cwd=folder, env=gridmap_env(),
            stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            preexec_fn=cap_memory, start_new_session=True,
        )
        try:
            stdout, stderr = process.communicate(timeout=limits.timeout)
            returncode: int | None = process.returncode
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            stdout, stderr = process.communicate()
            returncode = None
    finally:
        if stdin is not subprocess.DEVNULL:
            stdin.close()
    return Outcome(returncode, stdout, stderr, time.monotonic() - start, before,
                   snapshot(folder))


def run_cases(seed: int, indices: Iterable[int], corpus: Corpus, work: Path, *,
              jobs: int = 1, limits: Limits | None = None, keep: bool = False,
              on_result: Callable[[CaseResult], None] | None = None) -> list[CaseResult]:
    """Generate, run and check cases; keep the folders of failing ones when ``keep``."""
    limits = limits or Limits()

    def one(index: int) -> CaseResult:
        folder = work / f"case-{seed}-{index}"
        if folder.exists():
            shutil.rmtree(folder)
        case = make_case(seed, index, corpus, folder)
        outcome = run_one(case, folder, limits)
        result = CaseResult(case, outcome, check(case, outcome, folder), folder)
        if result.problems and keep:
            return result
        shutil.rmtree(folder, ignore_errors=True)
        result.folder = None
        return result

    results = []
    with ThreadPoolExecutor(max_workers=max(1, min(jobs, MAX_JOBS))) as pool:
        for result in pool.map(one, indices):
            results.append(result)
            if on_result:
                on_result(result)
    return results


def report(results: list[CaseResult], limits: Limits, full: bool = True) -> str:
    """Failures grouped by cause, most frequent first, one rerun command per cause.

    With ``full`` every failing case is listed under its cause, else only the first.
    """
    by_cause: dict[str, list[tuple[CaseResult, Problem]]] = {}
    for result in results:
        for problem in result.problems:
            by_cause.setdefault(problem.cause, []).append((result, problem))
    failed = sum(1 for result in results if result.problems)
    lines = [f"{failed} of {len(results)} cases broke the contract, "
             f"{len(by_cause)} distinct causes"]
    for cause, hits in sorted(by_cause.items(), key=lambda item: (-len(item[1]), item[0])):
        lines.append(f"\n{cause}: {len(hits)} case(s)")
        for result, problem in hits if full else hits[:1]:
            case = result.case
            lines.append(f"  case {case.index} ({case.label[:160]})")
            lines.append(f"    gridmap {shlex.join(case.argv)[:300]}")
            lines.append(f"    -> {problem.detail[:300]}")
            lines.append(f"    rerun: {result.rerun()}")
            if result.folder:
                lines.append(f"    by hand: {gridmap_command(case, result.folder, limits)}")
    return "\n".join(lines)
