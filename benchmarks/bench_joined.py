"""Several logs with ``--correct``, on real data: a benchmark bag split in two, joined again.

Each bag named (default ``aces``) is split by time into two ROS 1 bags in a temporary
folder (rosbags' reader and writer, the messages copied as they are: the second half's
odometry continues the first's frame), and ``build_map([first, second], correct=...)``
builds them as two chains. Printed: how they were joined (closures between the halves,
found around the poses or with no prior), the time, and the relations error of the joined
trajectory over the relations inside it (``bench_correct.py``'s metric), to compare with
the single log's in docs/correction.md.

    python benchmarks/bench_joined.py [aces intel ...]

Needs ../shared/real_logs (skips the logs it cannot find).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_correct import LOGS, REAL, read_relations, relation_errors


def split_bag(source: Path, folder: Path) -> tuple[Path, Path]:
    """``source`` as two bags, the messages before and after its middle stamp."""
    from rosbags.rosbag1 import Reader, Writer

    first, second = folder / f"{source.stem}.first.bag", folder / f"{source.stem}.second.bag"
    with Reader(source) as reader:
        middle = (reader.start_time + reader.end_time) // 2
        for path, keep in ((first, lambda t: t < middle), (second, lambda t: t >= middle)):
            with Writer(path) as writer:
                made = {}
                for connection, stamp, raw in reader.messages():
                    if not keep(stamp) and not connection.topic.startswith("/tf_static"):
                        continue
                    key = connection.id
                    if key not in made:
                        made[key] = writer.add_connection(
                            connection.topic, connection.msgtype,
                            msgdef=connection.msgdef.data, md5sum=connection.digest,
                            latching=getattr(connection.ext, "latching", 0))
                    writer.write(made[key], stamp, raw)
    return first, second


def main() -> int:
    from gridmap_cli.mapping.pipeline import build_map
    from gridmap_cli.slam import CorrectionSettings

    names = sys.argv[1:] or ["aces"]
    for name in names:
        bag, rel = LOGS[name]
        source = REAL / "ros1_bags" / bag
        if not source.exists():
            print(f"{name}: {source} not found, skipped")
            continue
        relations = read_relations(REAL / "relations" / rel)
        with tempfile.TemporaryDirectory() as tmp:
            halves = split_bag(source, Path(tmp))
            started = time.perf_counter()
            result = build_map(list(halves), correct=CorrectionSettings())
            wall = time.perf_counter() - started
        joint = result.joint
        assert joint is not None
        print(f"{name}: {joint.summary_line()}; searches between the halves "
              f"{joint.result.searches}; {wall:.1f} s wall (both passes, the map)")
        stamps = np.concatenate([c.result.poses.stamp_ns for c in joint.logs]) / 1e9
        x = np.concatenate([c.result.poses.x for c in joint.logs])
        y = np.concatenate([c.result.poses.y for c in joint.logs])
        yaw = np.concatenate([c.result.poses.yaw for c in joint.logs])
        order = np.argsort(stamps, kind="stable")
        inside = (relations[:, 0] >= stamps.min()) & (relations[:, 1] <= stamps.max())
        et, er = relation_errors(stamps[order], x[order], y[order], yaw[order],
                                 relations[inside])
        print(f"  relations ({int(inside.sum())}): {et.mean():.4f} ± {et.std():.4f} m, "
              f"{er.mean():.3f} ± {er.std():.3f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
