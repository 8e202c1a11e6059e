"""Write a finished map as the whole set of files, atomically.

``write_map(map, Path("out/lab"))`` writes, all together or not at all (see
:mod:`gridmap_cli.atomic`):

=========================  ==============================================================
``lab.pgm``                the image (binary P5), the file ``lab.yaml`` points at by default
                           (pixels: :mod:`.raster`, encoding: :mod:`.images`)
``lab.png``                the same pixels as PNG (RGBA with transparency in ``scale`` mode;
                           :mod:`.png`)
``lab.yaml``               the map_server / Nav2 descriptor (:mod:`.descriptor`)
``lab.npy``                the int8 grid, row 0 = lowest y (:mod:`.npy`)
``lab.logodds.npz``        the evidence: log-odds, or composed updates (:mod:`.npy`)
``lab.trajectory.csv``     the trajectory, when one is given
                           (:mod:`gridmap_cli.trajectories`)
=========================  ==============================================================

``scale`` mode: unknown cells are transparent, and PGM has no alpha channel. The PGM is
still written (grey levels as in the PNG, unknown cells grey 128 without transparency,
which is what Nav2's map_saver writes for ``--fmt pgm --mode scale``), but the YAML points
at the **PNG**, the only image that reloads with its unknown cells intact. Asking for a
scale YAML that points at the PGM is refused.
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gridmap_cli.atomic import OutputSet
from gridmap_cli.core.evidence import Evidence
from gridmap_cli.core.records import MAX_CELLS_PER_SIDE, GridMap, Pose2D
from gridmap_cli.errors import ParameterError
from gridmap_cli.loop_closures import LoopLine, format_loops_csv
from gridmap_cli.maps.conventions import (
    IMAGE_SUFFIXES,
    LOGODDS_SUFFIX,
    LOOPS_SUFFIX,
    NPY_SUFFIX,
    TRAJECTORY_SUFFIX,
    TUM_SUFFIX,
    YAML_SUFFIXES,
)
from gridmap_cli.maps.descriptor import format_map_yaml
from gridmap_cli.maps.images import pgm_chunks, png_rows
from gridmap_cli.maps.npy import check_occupancy_values, encode_sidecar, npy_chunks
from gridmap_cli.maps.png import png_chunks
from gridmap_cli.maps.raster import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    RasterImage,
    normalize_mode,
    rasterize,
    validate_thresholds,
)
from gridmap_cli.trajectories import format_trajectory_arrays, format_trajectory_csv, format_tum

log = logging.getLogger(__name__)

OUTPUT_SUFFIXES: tuple[str, ...] = (*IMAGE_SUFFIXES, YAML_SUFFIXES[0], NPY_SUFFIX)
"""A prefix ending in one of these has it removed (``-o map.yaml`` means prefix ``map``)."""


def output_prefix(prefix: str | os.PathLike[str]) -> Path:
    """Return the prefix without a trailing ``.pgm``/``.png``/``.yaml``/``.npy``, if any."""
    path = Path(prefix)
    if path.suffix.lower() in OUTPUT_SUFFIXES and path.stem:
        return path.with_name(path.stem)
    return path


def map_output_paths(prefix: str | Path) -> dict[str, Path]:
    """Return the paths :func:`write_map` uses, keyed by ``pgm``, ``png``, ``yaml``, ..."""
    base = output_prefix(prefix)

    def named(suffix: str) -> Path:
        return base.with_name(base.name + suffix)

    return {
        **{suffix.lstrip("."): named(suffix) for suffix in IMAGE_SUFFIXES},
        "yaml": named(YAML_SUFFIXES[0]),
        "npy": named(NPY_SUFFIX),
        "logodds": named(LOGODDS_SUFFIX),
        "trajectory": named(TRAJECTORY_SUFFIX),
        "tum": named(TUM_SUFFIX),
        "loops": named(LOOPS_SUFFIX),
    }


def write_map(
    map: GridMap,
    prefix: Path,
    *,
    mode: str = "trinary",
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
    trajectory: Iterable[tuple[int, Pose2D]] | None = None,
    yaml_image: str | None = None,
    evidence: Evidence | None = None,
    tum: bool = False,
    loops: Iterable[LoopLine] | None = None,
    per_log: Sequence[tuple[str, NDArray[np.int64], NDArray[np.float64]]] = (),
) -> list[Path]:
    """Write PREFIX.pgm, .png, .yaml, .npy (+ .logodds.npz, + .trajectory.csv) as one set.

    Args:
        map: the finished map.
        prefix: path without extension (``out/lab``); a trailing ``.pgm``, ``.png``,
            ``.yaml`` or ``.npy`` is dropped. Its folder must exist.
        mode: ``trinary`` (default), ``scale`` or ``raw``.
        occupied_thresh: saver occupied threshold (map_saver default 0.65).
        free_thresh: saver free threshold (map_saver default 0.25).
        trajectory: ``(stamp_ns, Pose2D)`` pairs to write as PREFIX.trajectory.csv.
        yaml_image: ``"pgm"`` or ``"png"``: the image the YAML points at. Default: the PGM
            for trinary and raw (as map_saver), the PNG for scale.
        evidence: the map's composed updates (same window), kept in the sidecar instead of
            its values, so that later merges are exact.
        tum: also write the trajectory as PREFIX.trajectory.tum (TUM, for evo).
        loops: accepted loop closures to write as PREFIX.loops.csv (a corrected build).
        per_log: ``(name, stamps, poses)`` per log of a build correcting several: each
            also written as PREFIX.<name>.trajectory.csv and PREFIX.<name>.trajectory.tum.

    Returns:
        The paths written, in the order pgm, png, yaml, npy, [logodds], [trajectory],
        [tum], [loops], [each log's csv and tum].

    Raises:
        ParameterError: bad mode, thresholds, image choice or map (nothing is written).
        OutputError: a file could not be written (existing files are left untouched).
    """
    name = normalize_mode(mode)
    occ, free = validate_thresholds(occupied_thresh, free_thresh)
    if yaml_image is None:
        yaml_image = "png" if name == "scale" else "pgm"
    yaml_image = str(yaml_image).lower().lstrip(".")
    if yaml_image not in ("pgm", "png"):
        raise ParameterError(f"the YAML can point at the pgm or the png, not {yaml_image!r}")
    if name == "scale" and yaml_image == "pgm":
        raise ParameterError(
            "scale mode needs transparency for unknown cells, which PGM cannot hold: "
            "point the YAML at the PNG"
        )
    if map.height > MAX_CELLS_PER_SIDE or map.width > MAX_CELLS_PER_SIDE:
        log.warning(
            "map is %d x %d cells: Nav2 (jazzy and later) rejects maps over %d cells a side",
            map.width,
            map.height,
            MAX_CELLS_PER_SIDE,
        )
    if not np.issubdtype(np.asarray(map.occupancy).dtype, np.integer):
        raise ParameterError(f"map occupancy must be integers, got {map.occupancy.dtype}")

    paths = map_output_paths(prefix)
    occupancy = check_occupancy_values(map.occupancy)
    if map.log_odds is not None and map.log_odds.shape != occupancy.shape:
        raise ParameterError(
            f"log-odds shape {map.log_odds.shape} differs from the grid's {occupancy.shape}"
        )
    # The tail of a build, spread over the cores: the images are encoded (zlib releases
    # the GIL) and the sidecar compressed on threads of their own, while this one formats
    # and writes the texts and the .npy.
    pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="gridmap-writer")
    try:
        sidecar = (pool.submit(encode_sidecar, map.log_odds, occupancy.shape, evidence)
                   if map.log_odds is not None or evidence is not None else None)
        written = _write_files(paths, occupancy, map, name, occ, free, yaml_image, pool,
                               sidecar, trajectory, tum, loops, per_log)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)  # its bytes are not wanted any more
        raise
    pool.shutdown()
    return written


def _write_files(paths: dict[str, Path], occupancy: NDArray[np.int8], map: GridMap,
                 name: str, occ: float, free: float, yaml_image: str,
                 pool: ThreadPoolExecutor, sidecar: Future[bytes] | None,
                 trajectory: Iterable[tuple[int, Pose2D]] | None, tum: bool,
                 loops: Iterable[LoopLine] | None,
                 per_log: Sequence[tuple[str, NDArray[np.int64], NDArray[np.float64]]],
                 ) -> list[Path]:
    """Format and write every file of :func:`write_map` as one set; the paths written.

    The images are written on a thread of ``pool`` and the sidecar's bytes come from
    ``sidecar`` (compressed meanwhile). Should anything fail, the images' thread is
    stopped at its next block and waited for before the set is discarded, so that no
    temporary file is written after the set has removed them.
    """
    yaml_text = format_map_yaml(
        paths[yaml_image].name,
        mode=name,
        resolution=map.resolution,
        origin=map.origin,
        occupied_thresh=occ,
        free_thresh=free,
    )
    with OutputSet() as out:
        write_images = out.stage_together((paths["pgm"], paths["png"]))
        stop = threading.Event()
        images = pool.submit(write_images, _images(occupancy, name, occ, free, stop))
        try:
            out.write_text(paths["yaml"], yaml_text)
            out.write_chunks(paths["npy"], npy_chunks(occupancy))
            # formatted while the sidecar is compressed, written after it (the set's order)
            csv_text = format_trajectory_csv(trajectory) if trajectory is not None else None
            tum_text = (format_tum(*_arrays(trajectory)) if tum and trajectory is not None
                        else None)
            loops_text = format_loops_csv(loops) if loops is not None else None
            if sidecar is not None:
                out.write_bytes(paths["logodds"], sidecar.result())
            if csv_text is not None:
                out.write_text(paths["trajectory"], csv_text)
            if tum_text is not None:
                out.write_text(paths["tum"], tum_text)
            if loops_text is not None:
                out.write_text(paths["loops"], loops_text)
            for log_name, stamps, poses in per_log:
                stem = paths["trajectory"].name[: -len(TRAJECTORY_SUFFIX)] + f".{log_name}"
                out.write_text(paths["trajectory"].with_name(stem + TRAJECTORY_SUFFIX),
                               format_trajectory_arrays(stamps, poses))
                out.write_text(paths["tum"].with_name(stem + TUM_SUFFIX),
                               format_tum(stamps, poses))
            images.result()
        except BaseException:
            stop.set()
            wait([images])
            raise
        return out.targets


def _arrays(trajectory: Iterable[tuple[int, Pose2D]]
            ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """A trajectory as ``(N,)`` stamps and ``(N, 3)`` poses (a build's gives them at once)."""
    arrays = getattr(trajectory, "arrays", None)
    if callable(arrays):
        return arrays()
    pairs = list(trajectory)
    stamps = np.asarray([stamp for stamp, _pose in pairs], dtype=np.int64)
    poses = np.asarray([(p.x, p.y, p.yaw) for _stamp, p in pairs], dtype=np.float64)
    return stamps, poses.reshape(len(pairs), 3)


ROW_BLOCK_CELLS = 1 << 22
"""Cells rasterised at a time: the images are written in row blocks, never held whole."""


def _images(occupancy: NDArray[np.int8], mode: str, occupied_thresh: float,
            free_thresh: float, stop: threading.Event | None = None,
            ) -> Iterator[tuple[bytes, bytes]]:
    """The PGM's and the PNG's next bytes, side by side: each row block is rasterised once.

    The two encoders take the same blocks in step (the PGM's header first), so one block
    is alive at a time. Once ``stop`` is set no further block is made (the files are not
    wanted any more).
    """
    height, width = occupancy.shape
    blocks = _image_blocks(occupancy, mode, occupied_thresh, free_thresh)
    if stop is not None:
        blocks = itertools.takewhile(lambda _block: not stop.is_set(), blocks)
    for_pgm, for_png = itertools.tee(blocks)
    pgm = pgm_chunks(for_pgm, width, height)
    png = png_chunks((png_rows(image) for image in for_png), width, height,
                     4 if mode == "scale" else 1)
    yield next(pgm), b""  # the header: no block read yet
    # each step: the PGM takes a block (kept by the tee), then the PNG the same one
    yield from itertools.zip_longest(pgm, png, fillvalue=b"")


def _image_blocks(occupancy: NDArray[np.int8], mode: str, occupied_thresh: float,
                  free_thresh: float) -> Iterator[RasterImage]:
    """The map's pixels in blocks of rows, top (highest y) first, each in image order."""
    height, width = occupancy.shape
    step = max(1, ROW_BLOCK_CELLS // max(1, width))
    for top in range(height, 0, -step):
        yield rasterize(occupancy[max(0, top - step) : top], mode, occupied_thresh,
                        free_thresh)
