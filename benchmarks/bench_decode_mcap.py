"""Decoding against mcap's raw iteration on the simulated fleet (issue 16, MCAP / ROS 2 CDR).

Generates the fleet (``sample_logs/make_fleet.py``: 6 robots x 300 s, MCAP, zstd chunks)
into a temporary folder, then measures per log, in this process, interleaved (round after
round of every figure on every log), best of ``--repeat``, wall and CPU seconds (every
thread of the process):

* **floor**: decompressing every chunk of the file and checking its CRC, one thread;
* **mcap raw**: ``mcap``'s ``make_reader(f).iter_messages()`` over every channel, no
  deserialising (the issue's reference);
* **read**: ``McapReader.events()`` of the build's topics, to records;
* **D**: a part of the build with the kernel call skipped, as ``bench_fleet.py
  --breakdown`` measures it (decoding, pose resolution, beam classification);

then the goal's ratio, D / mcap raw (CPU; the goal is at most 2x), per log and of the sums
over the logs. Each figure starts after a full garbage collection (see :func:`timed`).
The machine is shared: the load average is printed before and after. Run from the project
root::

    python benchmarks/bench_decode_mcap.py --repeat 5
    python benchmarks/bench_decode_mcap.py --robots 2 --seconds 60 --repeat 3
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

Figure = tuple[float, float]
"""(wall seconds, CPU seconds)."""


def timed(work: Callable[[], object]) -> Figure:
    """Wall and CPU seconds (every thread of this process) of ``work()``.

    The garbage collector runs a full pass first: otherwise a full pass over the heap that
    the rounds before left (10-60 ms here) falls inside whichever figure happens to cross
    the collector's threshold, the raw iteration on one log and D on another.
    """
    gc.collect()
    wall, cpu = time.perf_counter(), time.process_time()
    work()
    return time.perf_counter() - wall, time.process_time() - cpu


def floor(path: Path) -> Figure:
    """Decompress every chunk and check its CRC (the chunk records read beforehand)."""
    import zstandard
    from mcap.reader import SeekingReader

    from gridmap_cli.readers import dependency_internals as internals

    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
        assert summary is not None
        chunks = [internals.read_chunk(stream, index) for index in summary.chunk_indexes]
    assert all(chunk.compression == "zstd" for chunk in chunks)

    def work() -> None:
        for chunk in chunks:
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
            assert zlib.crc32(data) == chunk.uncompressed_crc

    return timed(work)


def mcap_raw(path: Path) -> Figure:
    """mcap's own iteration over every message, not deserialised."""
    from mcap.reader import make_reader

    def work() -> None:
        with path.open("rb") as stream:
            for _ in make_reader(stream).iter_messages():
                pass

    return timed(work)


def read(path: Path) -> Figure:
    """gridmap's read of the build's topics, to records."""
    from gridmap_cli.readers.mcap_log import McapReader

    def work() -> None:
        with McapReader(path) as reader:
            for _ in reader.events():
                pass

    return timed(work)


def decode_part(path: Path) -> Figure:
    """A part of the build, the kernel call skipped (``bench_fleet.py --breakdown``'s D)."""
    from gridmap_cli.core import evidence_kernel, raycast
    from gridmap_cli.mapping.parts import BuildJob, Part, run_part

    # a part's planes go through the evidence kernel; the stacked one is skipped too
    kernels = raycast.insert_beams_stacked, evidence_kernel.insert_beams_evidence

    def skipped(planes, mark, scan_id, sensors, *args):
        return scan_id + sensors.shape[0], 0, 0

    raycast.insert_beams_stacked = evidence_kernel.insert_beams_evidence = skipped
    try:
        return timed(lambda: run_part(Part(0, path), BuildJob(kernel="inline")))
    finally:
        raycast.insert_beams_stacked, evidence_kernel.insert_beams_evidence = kernels


FIGURES = {"floor": floor, "mcap raw": mcap_raw, "read": read, "D": decode_part}


def mcap_figures(fleet: list[Path], repeat: int) -> dict[str, dict[str, Figure]]:
    """Best (wall, CPU) of each figure per log over ``repeat`` interleaved rounds."""
    os.environ["GRIDMAP_KERNEL"] = "thread"
    from gridmap_cli.mapping.parts import BuildJob, Part, run_part
    from gridmap_cli.mapping.pipeline import build_map

    build_map(fleet[0])  # kernels loaded, readers imported
    run_part(Part(0, fleet[0]), BuildJob(kernel="inline"))
    runs: dict[str, dict[str, list[Figure]]] = {
        log.name: {name: [] for name in FIGURES} for log in fleet}
    for _ in range(repeat):
        for log in fleet:
            for name, figure in FIGURES.items():
                runs[log.name][name].append(figure(log))
    return {log: {name: (min(r[0] for r in got), min(r[1] for r in got))
                  for name, got in figures.items()} for log, figures in runs.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, str(ROOT / "sample_logs"))
        import make_fleet

        fleet = make_fleet.main([str(Path(tmp) / "fleet"), "--robots", str(args.robots),
                                 "--seconds", str(args.seconds)])
        figures = mcap_figures(fleet, args.repeat)
    print(f"fleet ({args.robots} x {args.seconds:g} s MCAP), best of {args.repeat} "
          "interleaved rounds, wall / CPU seconds:")
    names = list(FIGURES)
    print(f"  {'log':<14}" + "".join(f"{n:>16}" for n in names) + "   D / mcap raw (CPU)")
    ratios = []
    for log, got in figures.items():
        ratio = got["D"][1] / got["mcap raw"][1]
        ratios.append(ratio)
        print(f"  {log:<14}" + "".join(f"{got[n][0]:7.3f} /{got[n][1]:6.3f}  " for n in names)
              + f"  {ratio:5.2f}x")
    total = (sum(got["D"][1] for got in figures.values())
             / sum(got["mcap raw"][1] for got in figures.values()))
    print(f"  D / mcap raw: {min(ratios):.2f}-{max(ratios):.2f}x CPU, {total:.2f}x of the sums "
          "(goal: at most 2x)")
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
