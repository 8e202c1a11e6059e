from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from gridmap_cli.atomic import OutputSet
from gridmap_cli.core.records import GridMap, Pose2D
from gridmap_cli.errors import OutputError, ParameterError
from gridmap_cli.maps import outputs as map_outputs
from gridmap_cli.maps.loading import load_map
from gridmap_cli.maps.outputs import map_output_paths, output_prefix, write_map
from gridmap_cli.trajectories import read_trajectory_csv

from .nav2_golden import NAV2_TESTMAP, nav2_testmap_pgm

ALL_VALUES = np.arange(-1, 101, dtype=np.int16)


def _image_mode(path):
    with Image.open(path) as img:
        return img.mode


def _image_array(path):
    with Image.open(path) as img:
        return np.asarray(img)


def _all_values_map() -> GridMap:
    grid = np.resize(ALL_VALUES, 6 * 17).reshape(6, 17).astype(np.int8)
    return GridMap(grid, 0.05, (-3.0, 1.5))


def test_nav2_testmap_round_trip_trinary_pgm_and_png(tmp_path):
    m = GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0))
    paths = write_map(m, tmp_path / "testmap")
    assert [p.name for p in paths] == ["testmap.pgm", "testmap.png", "testmap.yaml", "testmap.npy"]
    assert (tmp_path / "testmap.pgm").read_bytes() == nav2_testmap_pgm()
    doc = yaml.safe_load((tmp_path / "testmap.yaml").read_text())
    assert doc == {
        "image": "testmap.pgm",
        "mode": "trinary",
        "resolution": 0.1,
        "origin": [2.0, 3.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    assert load_map(tmp_path / "testmap.yaml").map.occupancy.tolist() == NAV2_TESTMAP.tolist()
    # the YAML can point at the PNG instead
    write_map(m, tmp_path / "p", yaml_image="png")
    loaded = load_map(tmp_path / "p.yaml")
    assert loaded.image_path.name == "p.png"
    assert loaded.map.occupancy.tolist() == NAV2_TESTMAP.tolist()
    # PNG image: last image row is map row 0
    png = _image_array(tmp_path / "p.png")
    assert png[-1].tolist() == [254] * 10
    assert png[-2].tolist() == [0, 0, 0, 0, 254, 254, 0, 0, 0, 254]


def test_trinary_reload_is_unknown_for_in_between_values(tmp_path):
    grid = np.array([[-1, 0, 25, 30, 64, 65, 100]], dtype=np.int8)
    write_map(GridMap(grid, 1.0, (0.0, 0.0)), tmp_path / "t")
    got = load_map(tmp_path / "t.yaml").map.occupancy.tolist()
    assert got == [[-1, 0, 0, -1, -1, 100, 100]]


def test_scale_round_trip_exact_with_thresholds_0_and_1(tmp_path):
    m = _all_values_map()
    paths = write_map(m, tmp_path / "s", mode="scale", occupied_thresh=1.0, free_thresh=0.0)
    loaded = load_map(tmp_path / "s.yaml")
    assert loaded.image_path == tmp_path / "s.png"  # PGM cannot hold transparency
    assert loaded.mode == "scale"
    assert loaded.map.occupancy.tolist() == m.occupancy.tolist()
    assert tmp_path / "s.pgm" in paths
    assert _image_mode(tmp_path / "s.pgm") == "L"


def test_scale_round_trip_nav2_content(tmp_path):
    # Nav2 loadSaveMapModes: save Scale (png) -> reload -> same 0/100 content
    write_map(GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0)), tmp_path / "s", mode="scale")
    doc = yaml.safe_load((tmp_path / "s.yaml").read_text())
    assert (doc["occupied_thresh"], doc["free_thresh"]) == (0.65, 0.25)
    assert load_map(tmp_path / "s.yaml").map.occupancy.tolist() == NAV2_TESTMAP.tolist()


def test_raw_round_trip_every_value(tmp_path):
    m = _all_values_map()
    write_map(m, tmp_path / "r", mode="raw")
    for image in ("pgm", "png"):
        write_map(m, tmp_path / image, mode="raw", yaml_image=image)
        assert load_map(tmp_path / f"{image}.yaml").map.occupancy.tolist() == m.occupancy.tolist()


def test_scale_yaml_pointing_at_pgm_refused(tmp_path):
    with pytest.raises(ParameterError, match="PGM"):
        write_map(_all_values_map(), tmp_path / "x", mode="scale", yaml_image="pgm")
    assert list(tmp_path.iterdir()) == []


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    res=st.sampled_from([0.0125, 0.05, 1e-3, 0.1 + 0.2])
    | st.floats(min_value=1e-6, max_value=1e3, allow_nan=False),
    x=st.sampled_from([12345.123, -0.0125, 0.0]) | st.floats(-1e7, 1e7),
    y=st.floats(-1e7, 1e7),
)
def test_origin_and_resolution_round_trip(tmp_path, res, x, y):
    write_map(GridMap(NAV2_TESTMAP, res, (x, y)), tmp_path / "h")
    loaded = load_map(tmp_path / "h.yaml")
    assert loaded.map.resolution == res
    assert loaded.map.origin == (x, y)
    assert load_map(tmp_path / "h.npy").map.origin == (x, y)


def test_npy_logodds_and_trajectory_outputs(tmp_path):
    lo = np.full(NAV2_TESTMAP.shape, np.nan, dtype=np.float32)
    lo[1, 2] = 2.5
    m = GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0), lo)
    traj = [(10, Pose2D(2.05, 3.05, 0.0)), (20, Pose2D(2.5, 3.5, 1.5707963267948966))]
    paths = write_map(m, tmp_path / "lab.yaml", trajectory=iter(traj))
    names = [p.name for p in paths]
    assert names[-2:] == ["lab.logodds.npz", "lab.trajectory.csv"]
    grid = np.load(tmp_path / "lab.npy")
    assert grid.dtype == np.int8 and grid.tolist() == NAV2_TESTMAP.tolist()
    np.testing.assert_array_equal(np.load(tmp_path / "lab.logodds.npz")["log_odds"], lo)
    assert list(read_trajectory_csv(tmp_path / "lab.trajectory.csv")) == traj
    assert load_map(tmp_path / "lab.yaml").trajectory_path == tmp_path / "lab.trajectory.csv"
    assert load_map(tmp_path / "lab.npy").trajectory_path == tmp_path / "lab.trajectory.csv"
    assert load_map(tmp_path / "lab.npy").logodds_path == tmp_path / "lab.logodds.npz"


def test_prefix_handling():
    assert output_prefix(Path("out/lab.yaml")) == Path("out/lab")
    assert output_prefix(Path("out/lab.v1.2")) == Path("out/lab.v1.2")
    assert map_output_paths("out/lab.v1")["pgm"] == Path("out/lab.v1.pgm")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("exc", [OSError("disk full"), KeyboardInterrupt()])
def test_failure_in_the_middle_leaves_previous_files_untouched(tmp_path, monkeypatch, exc):
    write_map(GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0)), tmp_path / "m", trajectory=[])
    before = _snapshot(tmp_path)
    real = OutputSet.write_chunks

    def failing(self, name, chunks):
        if str(name).endswith(".npy"):  # after pgm, png and yaml were staged
            raise exc
        return real(self, name, chunks)

    monkeypatch.setattr(OutputSet, "write_chunks", failing)
    new_map = GridMap(np.zeros((4, 4), np.int8), 0.5, (9.0, 9.0))
    with pytest.raises(type(exc)):
        write_map(new_map, tmp_path / "m", trajectory=[])
    assert _snapshot(tmp_path) == before  # byte-identical, and no temporaries left


def test_failure_in_an_encoder_leaves_previous_files_untouched(tmp_path, monkeypatch):
    write_map(GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0)), tmp_path / "m")
    before = _snapshot(tmp_path)

    def broken(rows, width, height, channels=1):
        yield b"\x89PNG"
        raise RuntimeError("png encoder exploded")

    monkeypatch.setattr(map_outputs, "png_chunks", broken)
    with pytest.raises(RuntimeError):
        write_map(GridMap(np.zeros((2, 2), np.int8), 1.0, (0.0, 0.0)), tmp_path / "m")
    assert _snapshot(tmp_path) == before


def _logodds_map() -> GridMap:
    log_odds = np.linspace(-2.0, 2.0, 6 * 17, dtype=np.float32).reshape(6, 17)
    occupancy = np.rint(100.0 / (1.0 + np.exp(-log_odds.astype(np.float64)))).astype(np.int8)
    return GridMap(occupancy, 0.05, (-3.0, 1.5), log_odds)


def test_the_sidecar_is_compressed_beside_the_images_on_another_thread(tmp_path, monkeypatch):
    """The tail of a build: the sidecar's zlib runs while the images are encoded."""
    import threading

    threads = []
    real = map_outputs.encode_sidecar

    def noted(*args, **kwargs):
        threads.append(threading.current_thread())
        return real(*args, **kwargs)

    monkeypatch.setattr(map_outputs, "encode_sidecar", noted)
    write_map(_logodds_map(), tmp_path / "m")
    assert len(threads) == 1 and threads[0] is not threading.current_thread()
    with np.load(tmp_path / "m.logodds.npz") as npz:
        assert np.array_equal(npz["log_odds"], _logodds_map().log_odds)


@pytest.mark.parametrize("exc", [RuntimeError("zlib exploded"), MemoryError()])
def test_a_failure_compressing_the_sidecar_leaves_previous_files_untouched(
        tmp_path, monkeypatch, exc):
    write_map(_logodds_map(), tmp_path / "m", trajectory=[])
    before = _snapshot(tmp_path)

    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(map_outputs, "encode_sidecar", broken)
    with pytest.raises(type(exc)):
        write_map(GridMap(np.zeros((6, 17), np.int8), 0.5, (9.0, 9.0),
                          np.zeros((6, 17), np.float32)), tmp_path / "m", trajectory=[])
    assert _snapshot(tmp_path) == before


def test_a_failure_beside_the_images_thread_leaves_no_temporary_behind(tmp_path, monkeypatch):
    """The images are written on a thread of their own: when the other files fail, the
    set is discarded only once that thread has stopped, so it cannot write a temporary
    file after the set removed them."""
    import time

    write_map(_logodds_map(), tmp_path / "m", trajectory=[])
    before = _snapshot(tmp_path)
    stage_together = OutputSet.stage_together

    def slow(self, names):
        write = stage_together(self, names)

        def late(chunks):
            time.sleep(0.3)  # the images' thread has not opened its files when .npy fails
            return write(chunks)

        return late

    real = OutputSet.write_chunks

    def failing(self, name, chunks):
        if str(name).endswith(".npy"):
            raise OSError("disk full")
        return real(self, name, chunks)

    monkeypatch.setattr(OutputSet, "stage_together", slow)
    monkeypatch.setattr(OutputSet, "write_chunks", failing)
    with pytest.raises(OSError, match="disk full"):
        write_map(_logodds_map(), tmp_path / "m", trajectory=[])
    time.sleep(0.5)  # anything the thread would still do, it has done by now
    assert _snapshot(tmp_path) == before


def test_fsync_failure_replaces_nothing(tmp_path, monkeypatch):
    write_map(GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0)), tmp_path / "m")
    before = _snapshot(tmp_path)
    calls = []
    real_fsync = os.fsync

    def flaky(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(5, "I/O error")
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", flaky)
    with pytest.raises(OutputError, match="cannot write"):
        write_map(GridMap(np.zeros((2, 2), np.int8), 1.0, (0.0, 0.0)), tmp_path / "m")
    assert _snapshot(tmp_path) == before


def test_missing_or_readonly_destination(tmp_path):
    m = GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0))
    with pytest.raises(OutputError, match="does not exist"):
        write_map(m, tmp_path / "nope" / "m")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        write_map(m, tmp_path / "file" / "m")
    if os.geteuid() != 0:  # root ignores permissions
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            with pytest.raises(OutputError, match="not writable"):
                write_map(m, ro / "m")
        finally:
            ro.chmod(0o755)


def test_bad_parameters_write_nothing(tmp_path):
    m = GridMap(NAV2_TESTMAP, 0.1, (2.0, 3.0))
    with pytest.raises(ParameterError):
        write_map(m, tmp_path / "m", occupied_thresh=0.2, free_thresh=0.7)
    with pytest.raises(ParameterError):
        write_map(m, tmp_path / "m", mode="fake_mode")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
def test_files_written_in_small_row_blocks_equal_one_block(tmp_path, monkeypatch, mode):
    """The row blocks that bound memory change no pixel, no value and no .npy byte."""
    rng = np.random.default_rng(3)
    occupancy = rng.choice(np.array([-1, 0, 20, 50, 65, 100], np.int8), size=(37, 23))
    log_odds = rng.normal(size=(37, 23)).astype(np.float32)
    grid_map = GridMap(occupancy, 0.05, (-1.0, 2.0), log_odds)
    write_map(grid_map, tmp_path / "whole", mode=mode)
    monkeypatch.setattr(map_outputs, "ROW_BLOCK_CELLS", 50)  # 2 rows per block
    write_map(grid_map, tmp_path / "blocks", mode=mode)
    for suffix in (".pgm", ".npy"):
        assert (tmp_path / f"whole{suffix}").read_bytes() == \
            (tmp_path / f"blocks{suffix}").read_bytes(), suffix
    from PIL import Image

    with Image.open(tmp_path / "whole.png") as a, Image.open(tmp_path / "blocks.png") as b:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.load(tmp_path / "blocks.npy"), occupancy)
    with np.load(tmp_path / "blocks.logodds.npz") as sidecar:
        np.testing.assert_array_equal(sidecar["log_odds"], log_odds)


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_each_row_block_is_rasterised_once_for_both_images(tmp_path, monkeypatch, mode):
    """The PGM and the PNG share each block of rows: rasterised once, not once per image."""
    calls = []
    rasterize = map_outputs.rasterize

    def counting(rows, *args):
        calls.append(rows.shape[0])
        return rasterize(rows, *args)

    monkeypatch.setattr(map_outputs, "rasterize", counting)
    monkeypatch.setattr(map_outputs, "ROW_BLOCK_CELLS", 2 * 17)  # 2 rows a block: 3 blocks
    grid = _all_values_map()
    write_map(grid, tmp_path / "m", mode=mode)
    assert calls == [2, 2, 2]  # (the pixels: test_files_written_in_small_row_blocks...)
