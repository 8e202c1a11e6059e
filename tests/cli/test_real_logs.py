"""The commands on real recordings and a map made by other people (skipped when absent)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from .helpers import ok, read_yaml, run


def test_query_a_map_server_map_from_other_software(real_logs: Path) -> None:
    """mac_1st_floor_final: trinary, free_thresh 0.25, origin (-1.12, -39.4), 0.03 m."""
    yaml_path = real_logs / "reference_maps" / "mac_1st_floor_final.yaml"
    meta = read_yaml(yaml_path)
    with Image.open(yaml_path.with_name(meta["image"])) as img:
        gray = np.asarray(img.convert("L")).astype(float)
    height, width = gray.shape
    occ = 1.0 - gray[::-1] / 255.0  # row 0 = lowest y
    expected = np.where(occ <= meta["free_thresh"], 0,
                        np.where(occ >= meta["occupied_thresh"], 100, -1))
    rng = np.random.default_rng(7)
    rows = np.concatenate([rng.integers(0, height, 150),
                           np.argwhere(expected == 100)[:50, 0],
                           np.argwhere(expected == -1)[:50, 0]])
    cols = np.concatenate([rng.integers(0, width, 150),
                           np.argwhere(expected == 100)[:50, 1],
                           np.argwhere(expected == -1)[:50, 1]])
    x0, y0 = meta["origin"][:2]
    res = meta["resolution"]
    text = "".join(f"{float(x0 + (c + 0.5) * res)!r},{float(y0 + (r + 0.5) * res)!r}\n"
                   for r, c in zip(rows, cols, strict=True))
    result = ok(run("query", "--json", "--map", yaml_path, input=text))
    got = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(got) == len(rows)
    names = {0: "free", 100: "occupied", -1: "unknown"}
    for r, c, rec in zip(rows, cols, got, strict=True):
        assert rec["cell"] == [int(c), int(r)]
        assert rec["value"] == int(expected[r, c])
        assert rec["state"] == names[int(expected[r, c])]
    facts = json.loads(ok(run("info", yaml_path, "--json")).stdout)
    assert (facts["width"], facts["height"]) == (width, height)
    assert facts["occupied_cells"] == np.count_nonzero(expected == 100)
    assert facts["free_cells"] == np.count_nonzero(expected == 0)


def test_build_a_real_carmen_log(tmp_path: Path, real_logs: Path) -> None:
    log = real_logs / "carmen_corrected" / "intel-corrected.log.gz"
    result = ok(run("build", log, "-o", tmp_path / "intel", "--json", "-q", "-r", "0.1"))
    summary = json.loads(result.stdout)
    assert summary["scans_read"] == summary["scans_used"] == 910
    assert summary["beams"] == 910 * 180
    grid = np.load(tmp_path / "intel.npy")
    assert grid.shape == (summary["map"]["height"], summary["map"]["width"])
    # the Intel lab is roughly 30 x 30 m
    assert 25 < summary["map"]["size_m"][0] < 45 and 25 < summary["map"]["size_m"][1] < 45
    assert np.count_nonzero(grid >= 65) > 1000


def test_info_on_a_real_ros2_bag(real_logs: Path) -> None:
    bag = real_logs / "ros2_bags" / "turtlebot4-sqlite3"
    before = sorted(p.name for p in bag.iterdir())
    facts = json.loads(ok(run("info", bag, "--json")).stdout)
    assert facts["format"] == "rosbag2"
    assert {"name": "/scan", "type": "sensor_msgs/msg/LaserScan", "count": 357} in facts["topics"]
    assert facts["scans"] == 357
    assert facts["scan_topics"] == ["/scan"]
    assert sorted(p.name for p in bag.iterdir()) == before  # no -wal/-shm left beside it
