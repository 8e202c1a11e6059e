"""Merging maps built by gridmap: their evidence composed in order over the union extent.

Each map brings its log-odds sidecar: the composed updates when it kept them (then the
merge is exact: the same as building all the logs together, up to float rounding), or
its values, taken as one clamped addition of the value (the naive rule; exact for the
first map). Maps must share the resolution and the cell lattice. See docs/parallel.md.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from gridmap_cli.core.evidence import Evidence, EvidenceGrid, PlacedEvidence
from gridmap_cli.core.records import GridMap, Pose2D
from gridmap_cli.core.sensor_model import SensorModel
from gridmap_cli.errors import InputError, named_by
from gridmap_cli.maps.lattice import lattice_offset
from gridmap_cli.maps.loading import NO_OVERRIDES, LoadedMap, MapOverrides, load_map
from gridmap_cli.maps.npy import LOGODDS_SUFFIX, read_sidecar


@dataclass
class MergedMap:
    """The merged map, its composed updates, the joined trajectory and what was not exact.

    ``values_only`` are the maps after the first whose sidecars kept only values: each
    added its values as one clamped update, so the merge may differ from a build of all
    the logs together (the first map's values are exact: they start from nothing).
    """

    map: GridMap
    evidence: Evidence
    trajectory: list[tuple[int, Pose2D]] | None
    values_only: tuple[Path, ...] = ()

    @property
    def exact(self) -> bool:
        """Whether the merge equals building all the maps' logs together (up to rounding)."""
        return not self.values_only


def merge_maps(paths: Sequence[Path], clamp: tuple[float, float],
               overrides: MapOverrides = NO_OVERRIDES) -> MergedMap:
    """Merge the maps at ``paths`` (YAMLs or ``.npy`` with the YAML beside), in order.

    Args:
        paths: the maps, older first (their evidence composes in this order).
        clamp: the probability clamp the maps were built with (for value sidecars).
        overrides: the resolution and origin of each ``.npy`` with no YAML beside it
            (:meth:`~gridmap_cli.maps.loading.MapOverrides.unless_placed`).

    Raises:
        InputError: a map without its sidecar or placement (its YAML, or the overrides),
            or maps of different resolutions or lattices (nothing is merged).
        ParameterError: a clamp no build can have (named as ``--clamp``).
    """
    if not paths:
        raise InputError("no map given")
    named_by("--clamp", lambda: SensorModel.from_probabilities(clamp_min=clamp[0],
                                                               clamp_max=clamp[1]))
    loaded = [_loaded(Path(p), overrides) for p in paths]
    first = loaded[0].map
    low, high = (math.log(p / (1.0 - p)) for p in clamp)
    placed: list[PlacedEvidence] = []
    values_only: list[Path] = []
    for path, item in zip(paths, loaded, strict=True):
        m = item.map
        offsets = lattice_offset(m, first, (str(path), str(paths[0])))
        assert item.logodds_path is not None
        sidecar = read_sidecar(item.logodds_path, m.occupancy.shape)
        evidence = sidecar.evidence
        if evidence is None:
            if placed:
                values_only.append(Path(path))
            evidence = Evidence.from_log_odds(sidecar.log_odds, low, high)
        placed.append(PlacedEvidence(evidence, offsets[0], offsets[1]))
    total = placed[0]
    for later in placed[1:]:
        total = total.then(later)
    grid = EvidenceGrid.values_grid(total, first.resolution, first.origin)
    merged = grid.to_map(crop=False)
    return MergedMap(merged, total.evidence, _joined_trajectory(loaded), tuple(values_only))


def _loaded(path: Path, overrides: MapOverrides) -> LoadedMap:
    item = load_map(path, overrides.unless_placed(path))  # unplaced: refused there
    if item.logodds_path is None:
        prefix = (item.yaml_path or path).with_suffix("")
        raise InputError(
            f"{path}: no log-odds sidecar beside it ({prefix}{LOGODDS_SUFFIX}); its image "
            "alone has lost the evidence, so it cannot be merged (build it with gridmap)"
        )
    return item


def _joined_trajectory(loaded: list[LoadedMap]) -> list[tuple[int, Pose2D]] | None:
    """The maps' trajectories one after the other, when every map has one."""
    if any(item.trajectory_path is None for item in loaded):
        return None
    from gridmap_cli.trajectories import read_trajectory_csv

    def poses(item: LoadedMap) -> Iterator[tuple[int, Pose2D]]:
        assert item.trajectory_path is not None
        yield from read_trajectory_csv(item.trajectory_path)

    return list(itertools.chain.from_iterable(poses(item) for item in loaded))
