"""Map files that claim more than any map needs: refused from their header, in bounded memory.

The memory tests run ``gridmap`` in a child process whose address space is limited to what
it already uses plus a headroom (``RLIMIT_AS``), so a read that allocates what a file
claims fails there instead of on the machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gridmap_cli.errors import InputError
from gridmap_cli.maps.images import read_image
from gridmap_cli.maps.limits import check_map_size, format_bytes
from gridmap_cli.maps.loading import MapOverrides, load_map
from gridmap_cli.maps.npy_read import load_npy, read_npy_header

from .crafted import map_yaml, npy_header_only, png_bomb, png_header_only

ROOT = Path(__file__).resolve().parents[2]
MB = 1 << 20

LIMITED_GRIDMAP = """
import resource, sys
from pathlib import Path
from gridmap_cli.cli.main import cli
import gridmap_cli.maps.loading, gridmap_cli.maps.classify, gridmap_cli.maps.rendering
used = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
limit = used + int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
cli.main(sys.argv[2:], prog_name="gridmap")
"""

linux_only = pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")


def run_limited(headroom: int, *args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``gridmap ARGS`` in a child allowed ``headroom`` bytes beyond what it uses at start."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", LIMITED_GRIDMAP, str(headroom), *map(str, args)],
        capture_output=True, text=True, cwd=cwd, env=env, timeout=300,
    )


def one_error_line(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gridmap: error: "), proc.stderr[-2000:]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@linux_only
@pytest.mark.parametrize("command", [
    ["query", "0", "0", "--map", "m.yaml"],
    ["info", "m.yaml"],
    ["render", "m.yaml", "-o", "r.png"],
])
def test_a_948_kb_png_of_30000_squared_pixels_is_refused_in_bounded_memory(
    tmp_path: Path, command: list[str]
) -> None:
    png_bomb(tmp_path / "bomb.png", 30000)
    assert (tmp_path / "bomb.png").stat().st_size < 1_500_000
    map_yaml(tmp_path, "bomb.png")
    # 30000^2 pixels: 900 MB decoded plus 900 MB of grid; the child may have 600 MB more
    proc = run_limited(600 * MB, *command, cwd=tmp_path)
    one_error_line(proc, "bomb.png", "30000 x 30000", "1.8 GB of memory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bomb.png", "m.yaml"]


@linux_only
def test_a_large_legit_map_reads_at_about_two_bytes_a_pixel(tmp_path: Path) -> None:
    side = 6000  # 36 M pixels; the float64 decoding of old needed over 20 bytes a pixel
    png_bomb(tmp_path / "big.png", side, grey=0)  # all occupied
    map_yaml(tmp_path, "big.png")
    proc = run_limited(250 * MB, "info", "m.yaml", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert '"occupied_cells": 36000000' in proc.stdout


def test_image_sides_over_the_nav2_limit_are_refused_before_decoding(tmp_path: Path) -> None:
    # the pixel data is junk: decoding it would fail differently
    png_header_only(tmp_path / "wide.png", 40000, 10)
    with pytest.raises(InputError, match=r"wide\.png: map image is 40000 x 10, over the 32767"):
        load_map(map_yaml(tmp_path, "wide.png"))
    png_header_only(tmp_path / "junk.png", 20, 10)
    with pytest.raises(InputError, match=r"junk\.png: cannot read map image"):
        load_map(map_yaml(tmp_path, "junk.png"))


def test_check_map_size_edges() -> None:
    check_map_size(32767, 1, "m")
    check_map_size(1, 32767, "m")
    for width, height in [(32768, 1), (1, 32768), (0, 5), (5, 0)]:
        with pytest.raises(InputError):
            check_map_size(width, height, "m")
    assert format_bytes(1.8e9) == "1.8 GB" and format_bytes(640e6) == "640.0 MB"


def test_pillow_global_limit_is_neither_changed_nor_needed(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """An application that lowers pillow's limit keeps it; gridmap sizes maps itself."""
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 100)
    pixels = np.full((30, 40), 254, dtype=np.uint8)
    pixels[0, :] = 0
    Image.fromarray(pixels).save(tmp_path / "m.png")
    with pytest.raises(Image.DecompressionBombError):
        Image.open(tmp_path / "m.png")  # 1200 pixels > 2 x 100: pillow refuses
    gray, alpha = read_image(tmp_path / "m.png")
    assert np.array_equal(gray, pixels) and alpha is None
    loaded = load_map(map_yaml(tmp_path, "m.png"))
    assert int((loaded.map.occupancy == 100).sum()) == 40
    assert loaded.map.occupancy[-1].tolist() == [100] * 40  # image top row = highest map row
    assert Image.MAX_IMAGE_PIXELS == 100


@pytest.mark.parametrize("mode", ["L", "LA", "RGB", "RGBA", "P", "I;16", "1"])
def test_strip_decoding_matches_whole_image_conversion(tmp_path: Path, mode: str) -> None:
    """Rows decoded strip by strip equal pillow's conversion of the whole image."""
    import gridmap_cli.maps.images as images

    rng = np.random.default_rng(7)
    rgba = rng.integers(0, 256, size=(37, 23, 4), dtype=np.uint8)
    source = Image.fromarray(rgba).convert(mode) if mode != "I;16" else Image.fromarray(
        rng.integers(0, 65536, size=(37, 23), dtype=np.uint16)
    )
    source.save(tmp_path / "s.png")
    old = images._STRIP_PIXELS
    images._STRIP_PIXELS = 23 * 5  # five rows a strip: 8 strips, the last one short
    try:
        gray, alpha = read_image(tmp_path / "s.png")
    finally:
        images._STRIP_PIXELS = old
    with Image.open(tmp_path / "s.png") as whole:
        if mode == "I;16":
            values = np.asarray(whole, dtype=np.float64) / 257.0
            expected = np.clip(np.floor(values + 0.5), 0, 255).astype(np.uint8)
        else:
            has_alpha = whole.mode in ("LA", "RGBA") or "transparency" in whole.info
            base = whole.convert("RGBA") if has_alpha else whole
            expected = np.asarray(base.convert("L"))
            if has_alpha:
                assert np.array_equal(alpha, np.asarray(base.getchannel("A")))
    assert np.array_equal(gray, expected)


def test_npy_headers_are_checked_before_the_data_is_read(tmp_path: Path) -> None:
    npy_header_only(tmp_path / "huge.npy", (10**6, 10**6))
    with pytest.raises(InputError, match=r"1000000 x 1000000, over the 32767"):
        load_map(tmp_path / "huge.npy", MapOverrides(resolution=1.0, origin=(0.0, 0.0)))
    npy_header_only(tmp_path / "short.npy", (30000, 30000))
    with pytest.raises(InputError, match=r"truncated: the header claims 900000000 bytes"):
        load_map(tmp_path / "short.npy", MapOverrides(resolution=1.0, origin=(0.0, 0.0)))
    npy_header_only(tmp_path / "cube.npy", (2, 2, 2))
    with pytest.raises(InputError, match=r"2-D"):
        load_npy(tmp_path / "cube.npy", kinds="iu", what="a grid")
    npy_header_only(tmp_path / "obj.npy", (2, 2), descr="|O")
    with pytest.raises(InputError, match=r"expected a grid, got object"):
        load_npy(tmp_path / "obj.npy", kinds="iu", what="a grid")
    header = read_npy_header(npy_header_only(tmp_path / "h.npy", (3, 4), "<f4"))
    assert (header.shape, header.dtype, header.nbytes) == ((3, 4), np.dtype("<f4"), 48)


def test_a_huge_logodds_sidecar_is_left_out_or_refused(tmp_path: Path) -> None:
    Image.fromarray(np.full((2, 3), 254, dtype=np.uint8)).save(tmp_path / "m.pgm")
    map_yaml(tmp_path, "m.pgm")
    np.save(tmp_path / "m.npy", np.zeros((2, 3), dtype=np.int8))
    npy_header_only(tmp_path / "m.logodds.npy", (2**31, 2**31), "<f4")
    loaded = load_map(tmp_path / "m.yaml")  # the YAML and its image are the map
    assert loaded.map.log_odds is None
    # checked against the map's shape before anything is read
    assert any("m.logodds.npy" in note and "(2, 3)" in note for note in loaded.notes)
    with pytest.raises(InputError, match=r"m\.logodds\.npy.*\(2, 3\)"):
        load_map(tmp_path / "m.npy")


def test_npy_must_match_the_image_of_its_yaml(tmp_path: Path) -> None:
    Image.fromarray(np.full((2, 3), 254, dtype=np.uint8)).save(tmp_path / "m.pgm")
    map_yaml(tmp_path, "m.pgm")
    np.save(tmp_path / "m.npy", np.zeros((3, 2), dtype=np.int8))
    with pytest.raises(InputError, match=r"m\.npy: expected .* of 3 x 2 cells, got 2 x 3"):
        load_map(tmp_path / "m.npy")
    np.save(tmp_path / "m.npy", np.zeros((2, 3), dtype=np.int8))
    assert load_map(tmp_path / "m.npy").map.occupancy.shape == (2, 3)
