from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gridmap_cli.errors import InputError, ParameterError
from gridmap_cli.maps.descriptor import format_float, format_map_yaml, parse_map_yaml
from tests.cli.helpers import fails, run
from tests.test_safe_yaml import alias_bomb

finite = st.floats(allow_nan=False, allow_infinity=False)


def test_trinary_descriptor_text():
    text = format_map_yaml(
        "lab.pgm",
        mode="trinary",
        resolution=0.05,
        origin=(12345.123, -0.0125),
        occupied_thresh=0.7,
        free_thresh=0.25,
    )
    assert text == (
        "image: lab.pgm\n"
        "mode: trinary\n"
        "resolution: 0.05\n"
        "origin: [12345.123, -0.0125, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "# gridmap: image drawn with saver thresholds occupied_thresh=0.7 free_thresh=0.25\n"
    )
    # map_server sees only the keys; gridmap reads the saver thresholds back
    assert yaml.safe_load(text)["free_thresh"] == 0.196


def test_saver_thresholds_read_back(tmp_path: Path):
    path = tmp_path / "m.yaml"
    path.write_text(
        format_map_yaml(
            "m.pgm", mode="trinary", resolution=0.1, origin=(0.0, 0.0),
            occupied_thresh=0.65, free_thresh=0.25,
        )
    )
    desc = parse_map_yaml(path)
    assert (desc.occupied_thresh, desc.free_thresh) == (0.65, 0.196)
    assert desc.saver_thresholds == (0.65, 0.25)


def test_no_saver_comment_when_thresholds_are_the_descriptor_ones(tmp_path: Path):
    text = format_map_yaml(
        "m.pgm", mode="trinary", resolution=0.1, origin=(0.0, 0.0),
        occupied_thresh=0.65, free_thresh=0.196,
    )
    assert "#" not in text


def test_scale_and_raw_keep_user_thresholds():
    for mode in ("scale", "raw"):
        doc = yaml.safe_load(
            format_map_yaml(
                "m.png",
                mode=mode,
                resolution=1,
                origin=(0, 0),
                occupied_thresh=0.7,
                free_thresh=0.25,
            )
        )
        assert (doc["mode"], doc["occupied_thresh"], doc["free_thresh"]) == (mode, 0.7, 0.25)


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (12345.123, "12345.123"),
        (0.0125, "0.0125"),
        (1e-07, "1.0e-07"),
        (1e16, "1.0e+16"),
        (-0.0, "-0.0"),
        (3.0, "3.0"),
    ],
)
def test_format_float(value, text):
    assert format_float(value) == text


@settings(max_examples=300)
@given(res=finite.filter(lambda r: r > 0), x=finite, y=finite)
def test_resolution_and_origin_read_back_exactly(tmp_path_factory, res, x, y):
    folder = tmp_path_factory.mktemp("y")
    path = folder / "m.yaml"
    path.write_text(
        format_map_yaml(
            "m.pgm",
            mode="trinary",
            resolution=res,
            origin=(x, y),
            occupied_thresh=0.65,
            free_thresh=0.25,
        )
    )
    desc = parse_map_yaml(path)
    assert desc.resolution == res
    assert desc.origin == (x, y)
    assert math.copysign(1, desc.origin[0]) == math.copysign(1, x)
    assert desc.yaw == 0.0
    # and PyYAML (YAML 1.1) reads the same floats, not strings
    doc = yaml.safe_load(path.read_text())
    assert doc["resolution"] == res and doc["origin"][:2] == [x, y]


def test_nonfinite_refused():
    with pytest.raises(ParameterError):
        format_float(math.inf)
    with pytest.raises(ParameterError):
        format_map_yaml(
            "m.pgm",
            mode="trinary",
            resolution=0,
            origin=(0, 0),
            occupied_thresh=0.65,
            free_thresh=0.25,
        )


def test_odd_image_names_are_quoted_and_read_back(tmp_path: Path):
    for name in ("my map: v2.pgm", "#x.pgm", "true", "1e5", " lead.pgm", "ünï.png"):
        path = tmp_path / "m.yaml"
        path.write_text(
            format_map_yaml(
                name,
                mode="raw",
                resolution=1,
                origin=(0, 0),
                occupied_thresh=0.65,
                free_thresh=0.25,
            ),
            encoding="utf-8",
        )
        assert parse_map_yaml(path).image == name


GOOD = {
    "image": "m.pgm",
    "resolution": 0.1,
    "origin": [2.0, 3.0, 1.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def _write(tmp_path: Path, doc) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return path


@pytest.mark.parametrize("key", sorted(GOOD))
def test_missing_key_names_file_and_key(tmp_path, key):
    doc = {k: v for k, v in GOOD.items() if k != key}
    path = _write(tmp_path, doc)
    with pytest.raises(InputError, match=rf"bad\.yaml.*'{key}'"):
        parse_map_yaml(path)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"origin": [1.0, 2.0]}, "origin"),
        ({"origin": [1.0, 2.0, 0.0, 4.0]}, "origin"),
        ({"origin": "1 2 3"}, "origin"),
        ({"origin": [1.0, "a", 0.0]}, "origin"),
        ({"mode": "fancy"}, "mode"),
        ({"mode": 3}, "mode"),
        ({"image": ""}, "image"),
        ({"image": 5}, "image"),
        ({"resolution": -0.1}, "resolution"),
        ({"resolution": "fine"}, "resolution"),
        ({"resolution": True}, "resolution"),
        ({"negate": "maybe"}, "negate"),
        ({"occupied_thresh": [1]}, "occupied_thresh"),
        ({"free_thresh": ".nan"}, "free_thresh"),
    ],
)
def test_malformed_values(tmp_path, change, key):
    path = _write(tmp_path, {**GOOD, **change})
    with pytest.raises(InputError, match=rf"bad\.yaml.*'{key}'"):
        parse_map_yaml(path)


def test_not_yaml_or_not_mapping_or_missing(tmp_path):
    with pytest.raises(InputError, match="line 2"):
        parse_map_yaml(_write(tmp_path, "image: a\n  bad: [\n"))
    with pytest.raises(InputError, match="mapping"):
        parse_map_yaml(_write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(InputError, match="does not exist"):
        parse_map_yaml(tmp_path / "foo.yaml")
    with pytest.raises(InputError):
        parse_map_yaml("")


def test_mode_case_insensitive_default_and_negate_forms(tmp_path):
    path = _write(tmp_path, {**GOOD, "mode": "Scale", "negate": True})
    desc = parse_map_yaml(path)
    assert (desc.mode, desc.negate) == ("scale", 1)
    assert parse_map_yaml(_write(tmp_path, GOOD)).mode == "trinary"


def test_pyyaml_exponent_strings_are_numbers(tmp_path):
    # PyYAML (YAML 1.1) reads 1e-3 as a string; yaml-cpp as a double. Accept it.
    path = _write(
        tmp_path,
        "image: m.pgm\nresolution: 1e-3\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    assert parse_map_yaml(path).resolution == 0.001


def test_image_relative_to_yaml_and_home_expansion(tmp_path, monkeypatch):
    sub = tmp_path / "maps"
    sub.mkdir()
    (sub / "m.yaml").write_text(yaml.safe_dump(GOOD))
    monkeypatch.setenv("HOME", str(tmp_path))
    desc = parse_map_yaml("~/maps/m.yaml")
    assert desc.path == sub / "m.yaml"
    assert desc.image_path == sub / "m.pgm"
    (sub / "abs.yaml").write_text(yaml.safe_dump({**GOOD, "image": "/data/x.pgm"}))
    assert parse_map_yaml(sub / "abs.yaml").image_path == Path("/data/x.pgm")


@pytest.mark.parametrize(("text", "why"), [
    ("image: m.pgm\nresolution: " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
    ("image: m.pgm\nresolution: " + "9" * 5000 + "\n", "not valid YAML here"),
    # an alias bomb: quoting the 9-item origin in the message once meant 387 million values
    (alias_bomb() + "image: m.pgm\nresolution: 0.05\norigin: *a8\nnegate: 0\n"
     "occupied_thresh: 0.65\nfree_thresh: 0.196\n", r"line 6: refused: its aliases expand"),
])
def test_yaml_beyond_the_parser_limits_is_one_input_error(tmp_path: Path, text, why):
    """Found by the fuzzer: deep nesting (RecursionError) and huge integers (ValueError);
    and an alias bomb (issue 15)."""
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=why) as info:
        parse_map_yaml(path)
    assert len(str(info.value)) < 200


def test_a_huge_value_is_quoted_cut(tmp_path: Path):
    """Found by the fuzzer: a 100 KB origin string was echoed whole in the error line."""
    path = tmp_path / "m.yaml"
    path.write_text("image: m.pgm\nresolution: 0.05\norigin: ['" + "x" * 100_000 + "', 0, 0]\n"
                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(InputError, match="key 'origin' must be a number") as info:
        parse_map_yaml(path)
    assert len(str(info.value)) < len(str(path)) + 150


def test_a_device_named_as_map_yaml_is_refused_by_query(tmp_path: Path) -> None:
    """``/dev/zero`` behind a ``.yaml`` name: refused after 64 MiB, not read forever."""
    zero = tmp_path / "zero.yaml"
    zero.symlink_to("/dev/zero")
    fails(run("query", "0", "0", "--map", zero), 1,
          f"{zero}: refused: larger than the 64 MiB gridmap reads of a YAML file")
