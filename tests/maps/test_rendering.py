from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from gridmap_cli.core.records import GridMap, Pose2D
from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.rendering import (
    END_COLOR,
    START_COLOR,
    TRAJECTORY_COLOR,
    UNKNOWN_COLOR,
    choose_scale_bar_length,
    render_map,
    save_picture,
    world_to_pixel,
)


def _image_mode(path):
    with Image.open(path) as img:
        return img.mode


def _map(height=10, width=20) -> GridMap:
    return GridMap(np.zeros((height, width), dtype=np.int8), 0.5, (-1.0, 2.0))


def test_top_map_row_is_top_picture_row():
    m = _map(4, 3)
    m.occupancy[3, 1] = 100  # highest y
    m.occupancy[0, 0] = -1  # lowest y
    pic = render_map(m)
    assert pic.shape == (4, 3) and pic.dtype == np.uint8
    assert pic[0, 1] == 0
    assert pic[3, 0] == 205
    assert pic[1, 1] == 254


def test_upscaling_is_nearest_by_integer_factor():
    m = _map(4, 3)
    m.occupancy[3, 1] = 100
    pic = render_map(m, scale=5)
    assert pic.shape == (20, 15)
    assert (pic[0:5, 5:10] == 0).all()
    assert (pic[5:, :] == 254).all()
    for bad in (0, 1.5, -2, True):
        with pytest.raises(ParameterError):
            render_map(m, scale=bad)


def test_probability_style():
    m = GridMap(np.array([[0, 100, 50, -1]], dtype=np.int8), 1.0, (0.0, 0.0))
    rgb = render_map(m, style="probability")
    assert rgb.shape == (1, 4, 3)
    assert rgb[0, 0].tolist() == [255] * 3  # p = 0 -> white
    assert rgb[0, 1].tolist() == [0] * 3  # p = 1 -> black
    assert rgb[0, 2].tolist() == [128] * 3  # (1 - 0.5) * 255 = 127.5 -> 128
    assert tuple(rgb[0, 3]) == UNKNOWN_COLOR
    gray = render_map(m, style="probability", color=False)
    assert gray.shape == (1, 4) and gray[0, 3] == 205
    with pytest.raises(ParameterError):
        render_map(m, style="heatmap")


def test_world_to_pixel_matches_cells():
    m = _map()  # 20 x 10 cells of 0.5 m, origin (-1, 2)
    # centre of cell (col 3, row 1) -> pixel column 3, row 10 - 1 - 1 = 8
    assert world_to_pixel(m, -1.0 + 3.5 * 0.5, 2.0 + 1.5 * 0.5) == (3, 8)
    assert world_to_pixel(m, -1.0 + 3.5 * 0.5, 2.0 + 1.5 * 0.5, scale=4) == (14, 33)
    assert world_to_pixel(m, -1.0, 2.0 + 5.0 - 1e-9) == (0, 0)  # top-left corner


def test_trajectory_pixels():
    m = _map()
    # horizontal segment along map row 1 from cell col 2 to col 14 (cell centres)
    y = 2.0 + 1.5 * 0.5
    traj = [(1, Pose2D(-1.0 + 2.5 * 0.5, y, 0.0)), (2, Pose2D(-1.0 + 14.5 * 0.5, y, 0.0))]
    pic = render_map(m, trajectory=traj, line_width=1)
    assert pic.shape == (10, 20, 3)
    assert tuple(pic[8, 8]) == TRAJECTORY_COLOR  # on the line, picture row 10-1-1
    assert tuple(pic[2, 8]) == (254, 254, 254)  # far from it
    assert tuple(pic[8, 2]) == START_COLOR
    assert tuple(pic[8, 14]) == END_COLOR
    # scaled by 3: the same world point lands in the middle of its 3x3 block
    big = render_map(m, trajectory=traj, scale=3, line_width=1)
    assert tuple(big[8 * 3 + 1, 8 * 3 + 1]) == TRAJECTORY_COLOR
    # grey picture: everything black
    grey = render_map(m, trajectory=traj, color=False, line_width=1)
    assert grey.ndim == 2 and grey[8, 8] == 0 and grey[2, 8] == 254
    # (x, y) pairs and bare poses are accepted
    assert render_map(m, trajectory=[(0.0, 3.0), Pose2D(1.0, 3.0, 0)]).shape == (10, 20, 3)
    with pytest.raises(ParameterError):
        render_map(m, trajectory=["nope"])
    with pytest.raises(ParameterError, match="finite"):
        render_map(m, trajectory=[(float("nan"), 0.0)])
    far = render_map(m, trajectory=[(0.0, 3.0), (1e20, 3.0), (-1e15, -1e15)])
    assert far.shape == (10, 20, 3)


@pytest.mark.parametrize(
    ("limit", "length"),
    [(0.37, 0.2), (1.0, 1.0), (7.5, 5.0), (19.99, 10.0), (2.0, 2.0), (0.06, 0.05), (4999, 2000)],
)
def test_scale_bar_lengths_are_round(limit, length):
    assert choose_scale_bar_length(limit) == length


def test_scale_bar_is_drawn_bottom_left():
    m = GridMap(np.zeros((100, 200), dtype=np.int8), 0.05, (0.0, 0.0))  # 10 m wide
    pic = render_map(m, scale_bar=True)
    # a quarter of 10 m -> 2 m bar = 40 px, near the bottom-left corner
    assert (pic[:80] == 254).all()  # nothing drawn away from the bottom
    bar_rows = pic[-8:-3, :]
    cols = np.where((bar_rows == 0).any(axis=0))[0]
    assert cols.min() < 10
    assert cols.max() - cols.min() + 1 == 40


def test_save_picture(tmp_path):
    m = _map()
    grey = render_map(m)
    assert _image_mode(save_picture(grey, tmp_path / "a.PNG")) == "L"
    pgm = save_picture(grey, tmp_path / "a.pgm").read_bytes()
    assert pgm.startswith(b"P5\n20 10\n255\n") and len(pgm) == 13 + 200
    rgb = render_map(m, trajectory=[(0.0, 3.0), (1.0, 3.0)])
    assert _image_mode(save_picture(rgb, tmp_path / "b.png")) == "RGB"
    with pytest.raises(ParameterError, match="grey"):
        save_picture(rgb, tmp_path / "b.pgm")
    with pytest.raises(ParameterError, match="format"):
        save_picture(grey, tmp_path / "b.jpg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.PNG", "a.pgm", "b.png"]


def test_render_refuses_a_picture_beyond_the_pixel_budget():
    import numpy as np
    import pytest

    from gridmap_cli.core.records import GridMap
    from gridmap_cli.errors import ParameterError
    from gridmap_cli.maps.rendering import MAX_PICTURE_PIXELS, render_map

    side = 8192  # 8192^2 x 4^2 = 2^30 pixels: the budget exactly; x5 is over it
    grid = GridMap(np.zeros((side, side), dtype=np.int8), 0.05, (0.0, 0.0))
    assert side * side * 16 == MAX_PICTURE_PIXELS
    with pytest.raises(ParameterError, match="smaller --scale"):
        render_map(grid, scale=5)
