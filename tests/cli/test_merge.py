"""gridmap merge: the maps of a log's halves give the map of the whole log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from .helpers import SAMPLES, fails, ok, read_yaml, run, snapshot


def classes(npy: Path) -> np.ndarray:
    grid = np.load(npy)
    return np.where(grid < 0, -1, np.where(grid >= 65, 1, np.where(grid <= 25, 0, 2)))


def agreement(a: Path, b: Path) -> float:
    ca, cb = classes(a), classes(b)
    assert ca.shape == cb.shape
    seen = (ca >= 0) | (cb >= 0)
    return float((ca == cb)[seen].mean())


@pytest.fixture(scope="module")
def halves(tmp_path_factory) -> Path:
    """Maps of building.csv's first and second halves and of the whole, with and without
    the composed updates."""
    out = tmp_path_factory.mktemp("halves")
    log = SAMPLES / "building.csv"
    for name, window, extra in (("first", ("--end", "7"), ()), ("second", ("--start", "7"), ()),
                                ("first_e", ("--end", "7"), ("--keep-evidence",)),
                                ("second_e", ("--start", "7"), ("--keep-evidence",)),
                                ("whole", (), ())):
        ok(run("build", log, *window, *extra, "--margin", "0", "-q", "-o", out / name))
    return out


def test_merging_the_halves_gives_the_whole_log(halves: Path, tmp_path: Path) -> None:
    result = ok(run("merge", halves / "first_e.yaml", halves / "second_e.yaml", "-o",
                    tmp_path / "both", "--json"))
    summary = json.loads(result.stdout)
    assert summary["exact"] is True
    assert read_yaml(tmp_path / "both.yaml")["origin"] == read_yaml(halves / "whole.yaml")["origin"]
    assert agreement(tmp_path / "both.npy", halves / "whole.npy") >= 0.999
    assert "2 maps merged" in result.stderr
    naive = ok(run("merge", halves / "first.yaml", halves / "second.yaml", "-o",
                   tmp_path / "naive", "--json"))
    assert json.loads(naive.stdout)["exact"] is False
    assert agreement(tmp_path / "naive.npy", halves / "whole.npy") >= 0.995
    stamps = (tmp_path / "both.trajectory.csv").read_text().splitlines()
    assert len(stamps) == 1 + 60  # header and every scan of both halves


def test_an_older_plain_sidecar_still_merges(halves: Path, tmp_path: Path) -> None:
    for suffix in (".yaml", ".pgm", ".npy"):
        (tmp_path / f"old{suffix}").write_bytes((halves / f"first{suffix}").read_bytes())
    yaml_path = tmp_path / "old.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("first.pgm", "old.pgm"))
    with np.load(halves / "first.logodds.npz") as members:
        np.save(tmp_path / "old.logodds.npy", members["log_odds"])
    ok(run("merge", yaml_path, halves / "second.yaml", "-o", tmp_path / "both"))
    assert agreement(tmp_path / "both.npy", halves / "whole.npy") >= 0.995


def test_a_map_without_its_sidecar_is_refused(halves: Path, tmp_path: Path) -> None:
    for suffix in (".yaml", ".pgm"):
        (tmp_path / f"bare{suffix}").write_bytes((halves / f"first{suffix}").read_bytes())
    bare = tmp_path / "bare.yaml"
    bare.write_text(bare.read_text().replace("first.pgm", "bare.pgm"))
    before = snapshot(tmp_path)
    fails(run("merge", bare, halves / "second.yaml", "-o", tmp_path / "out"), 1,
          "no log-odds sidecar", "bare.logodds.npz")
    assert snapshot(tmp_path) == before


def test_maps_off_the_lattice_are_refused(halves: Path, tmp_path: Path) -> None:
    for suffix in (".pgm", ".logodds.npz"):
        (tmp_path / f"off{suffix}").write_bytes((halves / f"second{suffix}").read_bytes())
    text = (halves / "second.yaml").read_text().replace("second.pgm", "off.pgm")
    x = read_yaml(halves / "second.yaml")["origin"][0]
    (tmp_path / "off.yaml").write_text(text.replace(f"[{x!r},", f"[{x + 0.025!r},", 1))
    before = snapshot(tmp_path)
    fails(run("merge", halves / "first.yaml", tmp_path / "off.yaml", "-o", tmp_path / "out"),
          1, "not a whole number")
    assert snapshot(tmp_path) == before


def test_maps_of_another_resolution_are_refused(halves: Path, tmp_path: Path) -> None:
    ok(run("build", SAMPLES / "building.csv", "-r", "0.1", "-q", "-o", tmp_path / "coarse"))
    fails(run("merge", halves / "first.yaml", tmp_path / "coarse.yaml", "-o",
              tmp_path / "out"), 1, "resolution")
    assert not (tmp_path / "out.yaml").exists()


def test_the_help_example_merges_into_the_whole_log_build_cell_for_cell(tmp_path: Path,
                                                                         monkeypatch) -> None:
    from .test_help_examples import as_run, help_examples

    (tmp_path / "sample_logs").symlink_to(SAMPLES, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    examples = [example for command, example in help_examples() if command == "merge"]
    assert examples[-1].startswith("gridmap merge ")
    for example in examples:
        args, _feed = as_run(example, tmp_path)
        ok(run(*args))
    merged = as_run(examples[-1], tmp_path)[0]
    both = Path(merged[merged.index("-o") + 1])
    ok(run("build", "sample_logs/building.csv", "-q", "-o", tmp_path / "whole"))
    for key in ("resolution", "origin"):
        assert read_yaml(both.with_suffix(".yaml"))[key] == read_yaml(tmp_path / "whole.yaml")[key]
    assert np.array_equal(np.load(both.with_suffix(".npy")), np.load(tmp_path / "whole.npy"))


def test_the_summary_names_the_maps_merged_from_values_only(halves: Path,
                                                             tmp_path: Path) -> None:
    one = ok(run("merge", halves / "first_e.yaml", "-o", tmp_path / "one"))
    assert "1 map merged (exact" in one.stderr and "warning" not in one.stderr
    exact = ok(run("merge", halves / "first.yaml", halves / "second_e.yaml", "-o",
                   tmp_path / "exact"))  # a first map's values start from nothing: exact
    assert "2 maps merged (exact" in exact.stderr and "warning" not in exact.stderr
    naive = ok(run("merge", halves / "first_e.yaml", halves / "second.yaml", "-o",
                   tmp_path / "naive"))
    warning, summary = naive.stderr.splitlines()
    assert warning.startswith(f"gridmap: warning: {halves / 'second.yaml'} merged from its "
                              "values only (its sidecar kept no composed updates; build it "
                              "with --keep-evidence)")
    assert "may differ from a build of all the logs together" in warning
    assert str(halves / "first_e.yaml") not in warning
    assert "2 maps merged (1 from values only: may differ from a whole-log build)" in summary


def test_a_npy_without_its_yaml_is_placed_by_the_options_it_is_told_of(
        halves: Path, tmp_path: Path) -> None:
    for suffix in (".npy", ".logodds.npz"):
        (tmp_path / f"first{suffix}").write_bytes((halves / f"first_e{suffix}").read_bytes())
    meta, second = read_yaml(halves / "first_e.yaml"), halves / "second_e.yaml"
    line = fails(run("merge", tmp_path / "first.npy", second, "-o", tmp_path / "out"), 1,
                 "first.npy: no first.yaml beside it")
    assert line.split("give them (", 1)[1].rstrip(")") == "--resolution R --origin X,Y"
    x, y, _yaw = meta["origin"]
    result = ok(run("merge", tmp_path / "first.npy", second, "-o", tmp_path / "placed",
                    "--resolution", meta["resolution"], "--origin", f"{x!r},{y!r}"))
    assert "warning" not in result.stderr
    ok(run("merge", halves / "first_e.yaml", second, "-o", tmp_path / "yamls"))
    assert read_yaml(tmp_path / "placed.yaml")["origin"] == read_yaml(
        tmp_path / "yamls.yaml")["origin"]
    assert np.array_equal(np.load(tmp_path / "placed.npy"), np.load(tmp_path / "yamls.npy"))


def test_placing_options_that_place_no_map_are_said_unused(halves: Path,
                                                            tmp_path: Path) -> None:
    result = ok(run("merge", halves / "first_e.yaml", halves / "second_e.yaml", "-o",
                    tmp_path / "both", "--origin", "0,0"))
    assert result.stderr.splitlines()[0] == (
        "gridmap: warning: --origin unused: it places only a .npy with no YAML beside it, "
        "and every map given has its YAML")
    assert read_yaml(tmp_path / "both.yaml")["origin"] != [0.0, 0.0, 0.0]
