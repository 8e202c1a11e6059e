"""What one fuzz case runs: its inputs, copied and mutated, and its command line.

A case lives in a folder of its own: ``in/`` holds its inputs, ``out/`` the previous
outputs (a known map ``out/map.*`` and a picture ``out/picture.png``) that a failing
command must leave as they were. Commands use paths relative to the case folder, so
the printed command reruns it. Three families:

* ``log``: one sample log damaged (bytes or structure), then ``build`` or ``info``;
* ``options``: a sample log (mostly intact) built with odd option values;
* ``map``: the base map with one file damaged and/or odd arguments, then ``query``,
  ``render`` or ``info``.
"""

from __future__ import annotations

import functools
import random
import shutil
from dataclasses import dataclass
from pathlib import Path

from tests.fuzz.corpus import LOGS, MAP_FILES, Corpus, copy_log, copy_map
from tests.fuzz.mutators import Mutator, damage_bytes, npy_header, pgm_header, png_header
from tests.fuzz.structured import ODD_NUMBERS, edit_json, edit_table, edit_yaml

EDITORS: dict[str, tuple[Mutator, ...]] = {
    "csv": (damage_bytes, edit_table, edit_table),
    "clf": (damage_bytes, functools.partial(edit_table, sep=" "), functools.partial(
        edit_table, sep=" ")),
    "json": (damage_bytes, edit_json, edit_json),
    "yaml": (damage_bytes, edit_yaml, edit_yaml),
    "binary": (damage_bytes,),
    "pgm": (damage_bytes, pgm_header),
    "png": (damage_bytes, png_header, png_header),
    "npy": (damage_bytes, npy_header, npy_header),
}
"""Editors by kind of file; structure-aware ones twice as likely as byte damage."""

FORMATS = ("csv", "json", "mcap", "rosbag1", "rosbag2", "carmen")
ODD_FLOATS = ("1e308", "-1e308", "1e-320", "0", "-1", "nan", "inf", "abc", "1e19", "-0")
ODD_PAIRS = ("1e308,1e308", "-1e308,0", "nan,0", "0", "0,0,0", "1e-320,0", "-8,-5", "a,1", ",")
ODD_POSES = ("1e308,0,0", "0,0,1e308", "0,0,90deg", "nan,0,0", "0,0", "0,0,1e308deg",
             "1e-320,0,0", "0,0,infdeg", "-1e308,-1e308,0", "0,0,0")
ODD_OPTIONS: dict[str, tuple[str, ...]] = {
    "-r": (*ODD_FLOATS, "1e-9", "0.0001", "0.001", "100", "1e-3", "0.5"),
    "--size": ("0x0", "1x1", "16000x16000", "32767x32767", "32768x10", "99999999999x1",
               "-5x5", "x", "10x", "1e3x10", "300x200", "200x300"),
    "--origin": ODD_PAIRS,
    "--pose": ODD_POSES,
    "--sensor-offset": ODD_POSES,
    "--start": (*ODD_FLOATS, "1000", "5", "14.7"),
    "--end": (*ODD_FLOATS, "1000", "5", "0.1"),
    "--clamp": ("0,1", "1,0", "0.5,0.5", "nan,nan", "-1,2", "0.1", "1e-320,0.99",
                "0.12,0.97,0.5", "0.4,0.6"),
    "--hit": (*ODD_FLOATS, "0.5", "1", "2", "0.9999999999999999"),
    "--miss": (*ODD_FLOATS, "0.5", "1", "1e-300", "0.0000001"),
    "--accuracy": (*ODD_FLOATS, "0.5", "1", "0.51", "0.99"),
    "--occupied-thresh": (*ODD_FLOATS, "1", "0.25", "1.5", "0.1"),
    "--free-thresh": (*ODD_FLOATS, "1", "0.65", "0.9", "0.001"),
    "--min-range": (*ODD_FLOATS, "100", "7.9"),
    "--max-range": (*ODD_FLOATS, "100", "0.01", "0.5"),
    "--clear-no-return": (*ODD_FLOATS, "1e6", "8", "0.01"),
    "--margin": ("0", "-1", "1000000000", "99999999999999999999", "abc", "20000"),
    "--max-gap": (*ODD_FLOATS, "1e-9"),
    "--mode": ("scale", "raw", "trinary", "bogus"),
    "--scan-topic": ("scan", "/scan=1e308", "/scan=0.5", "=", "/scan=abc", "/nope", "/odom",
                     "/tf", "/scan=nan", "/scan=1"),
    "--odom-topic": ("/odom", "odom", "/scan", "/tf", "/nope"),
    "--pose-source": ("inline", "tf", "odom", "trajectory", "fixed", "auto"),
    "--fixed-frame": ("map", "laser", "base_link", "", "odom", "/odom", "nope"),
    "--base-frame": ("laser", "odom", "nope", "base_link", ""),
    "--format": FORMATS,
    "--angle-unit": ("deg", "rad"),
    "--range-unit": ("mm", "m"),
    "--carmen-angles": ("ros", "carmen"),
}
"""Option values at and beyond the edges of what each option accepts."""

BUILD_PREFIXES = ("out/map.yaml", "out/map.png", "out/sub/missing/map", "out", "out/",
                  "out/" + "m" * 300, "out/.hidden", "out/map.v2", "out/ma p", "in/")
RENDER_OUTPUTS = ("out/picture.pgm", "out/picture.PNG", "out/picture.jpg", "out/picture",
                  "out/missing/p.png", "out", "out/" + "p" * 300 + ".png", "in/map.png")
ODD_COORDS = (*ODD_NUMBERS, "nan", "inf", "1e999", "0x10", "1_0", "abc", "", " 1", "-7.3",
              "9.9e307", "-0.05", "16.6")


@dataclass
class Case:
    """One fuzz case, ready to run in its folder.

    Attributes:
        seed, index: what the case was generated from.
        label: the input and what was done to it, for the report.
        argv: arguments after ``python -m gridmap_cli``, paths relative to the case folder.
        stdin: a file of the case folder fed to stdin (else stdin is empty).
        writes: the output prefix (build) or the picture (render) the command may write.
        points: how many answers a successful ``query`` prints (None: not known).
    """

    seed: int
    index: int
    label: str
    argv: list[str]
    stdin: str | None = None
    writes: str | None = None
    points: int | None = None

    @property
    def command(self) -> str:
        """The gridmap subcommand."""
        return self.argv[0]


def make_case(seed: int, index: int, corpus: Corpus, folder: Path) -> Case:
    """Write case ``index`` of ``seed`` into the empty ``folder`` and describe it."""
    rng = random.Random(f"{seed}:{index}")
    (folder / "in").mkdir(parents=True)
    (folder / "out").mkdir()
    copy_map(corpus, folder / "out")  # the previous map, which must survive a failure
    shutil.copyfile(corpus.map_dir / "map.png", folder / "out" / "picture.png")
    family = rng.choices((_log_case, _options_case, _map_case), weights=(45, 20, 35))[0]
    label, argv, extra = family(rng, corpus, folder)
    case = Case(seed, index, label, argv, **extra)
    if case.command == "build":
        case.writes = _build_prefix(argv)
    elif case.command == "render":
        case.writes = render_output(argv)
    return case


def mutate_file(rng: random.Random, path: Path, kind: str) -> str:
    """Apply a random editor of ``kind`` to the file in place; return its note."""
    data, note = rng.choice(EDITORS[kind])(rng, path.read_bytes())
    path.write_bytes(data)
    return note


def _mutated_log(rng: random.Random, folder: Path, damage: bool) -> tuple[str, str]:
    """Copy a random sample log into ``in/``, damaged or not; return (argument, label)."""
    key = rng.choice(sorted(LOGS))
    sample = LOGS[key]
    path = copy_log(sample, folder / "in")
    label = key
    if damage:
        inner = rng.choice(sorted(sample.editable))
        note = mutate_file(rng, path / inner if inner else path, sample.editable[inner])
        label = f"{key}/{inner or sample.name}: {note}"
    argument = path.relative_to(folder).as_posix()
    if key == "rosbag2" and rng.random() < 0.2:
        argument += "/metadata.yaml"
    return argument, label


def _log_case(rng: random.Random, corpus: Corpus, folder: Path) -> tuple[str, list[str], dict]:
    log, label = _mutated_log(rng, folder, damage=True)
    if rng.random() < 0.25:
        argv = ["info", log, *_maybe(rng, 0.5, "--json"), *_maybe(rng, 0.2, "--quick")]
        return label, argv, {}
    logs = [log]
    if rng.random() < 0.1:  # several logs in one map, one of them damaged
        logs.append(_mutated_log(rng, folder, damage=False)[0])
    argv = ["build", *logs, "-o", "out/map", *_maybe(rng, 0.2, "--skip-bad"),
            *_maybe(rng, 0.2, "--json")]
    if rng.random() < 0.08:
        argv += ["--format", rng.choice(FORMATS)]
    return label, argv, {}


def _options_case(rng: random.Random, corpus: Corpus,
                  folder: Path) -> tuple[str, list[str], dict]:
    log, label = _mutated_log(rng, folder, damage=rng.random() < 0.2)
    options: list[str] = []
    for name in rng.sample(sorted(ODD_OPTIONS), rng.choice((1, 1, 2, 3))):
        options += [name, rng.choice(ODD_OPTIONS[name])]
        partner = {"--size": "--origin", "--origin": "--size"}.get(name)
        if partner and rng.random() < 0.8:
            options += [partner, rng.choice(("-8,-5", "300x200", *ODD_OPTIONS[partner]))]
    if rng.random() < 0.15:
        options += ["--trajectory", _trajectory_file(rng, corpus, folder)]
    prefix = rng.choice(("out/map",) * 3 + BUILD_PREFIXES)
    argv = ["build", log, "-o", prefix, *options, *_maybe(rng, 0.3, "--json")]
    if rng.random() < 0.05:  # no -o at all: map.* in the case folder
        argv.remove("-o")
        argv.remove(prefix)
    return f"{label} {' '.join(options)[:120]}", argv, {}


def _trajectory_file(rng: random.Random, corpus: Corpus, folder: Path) -> str:
    """A trajectory for ``--trajectory``: the base map's or a TUM file, maybe damaged."""
    name = rng.choice(("map.trajectory.csv", "trajectory.tum"))
    source = corpus.tum if name == "trajectory.tum" else corpus.map_dir / name
    target = folder / "in" / name
    if not target.exists():
        shutil.copyfile(source, target)
        if rng.random() < 0.5:
            mutate_file(rng, target, "csv")
    return rng.choice((f"in/{name}",) * 4 + ("in/missing.csv", "in", "out/map.yaml"))


def _map_case(rng: random.Random, corpus: Corpus, folder: Path) -> tuple[str, list[str], dict]:
    copy_map(corpus, folder / "in")
    mutated, label = "", "map"
    if rng.random() < 0.75:
        mutated = rng.choice(sorted(MAP_FILES))
        target = folder / "in" / mutated
        if mutated == "map.png" and rng.random() < 0.25:
            shutil.copyfile(corpus.bomb, target)
            note = "png_bomb"
        else:
            note = mutate_file(rng, target, MAP_FILES[mutated])
        if mutated == "map.png":  # the YAML names the PNG, so the damage is read
            yaml_path = folder / "in" / "map.yaml"
            yaml_path.write_text(yaml_path.read_text().replace("map.pgm", "map.png"))
        label = f"map/{mutated}: {note}"
    by_yaml = mutated in ("map.yaml", "map.pgm", "map.png") or rng.random() < 0.6
    map_arg = "in/map.yaml" if by_yaml else "in/map.npy"
    command = rng.choices(("query", "render", "info"), weights=(45, 35, 20))[0]
    if mutated == "map.trajectory.csv":  # only render reads it
        return label, [*_render_argv(rng, corpus, folder, map_arg), "--trajectory"], {}
    if command == "info":
        return label, ["info", map_arg, *_maybe(rng, 0.5, "--json")], {}
    if command == "render":
        return label, _render_argv(rng, corpus, folder, map_arg), {}
    return (label, *_query_argv(rng, folder, map_arg))


def _render_argv(rng: random.Random, corpus: Corpus, folder: Path, map_arg: str) -> list[str]:
    output = rng.choice(("out/picture.png",) * 4 + RENDER_OUTPUTS)
    argv = ["render", map_arg, "-o", output]
    if rng.random() < 0.4:
        argv += ["--scale", rng.choice(("2", "4", "64", "0", "65", "-1", "16"))]
    argv += [*_maybe(rng, 0.4, "--style", "probability"), *_maybe(rng, 0.1, "--no-scale-bar")]
    if rng.random() < 0.3:
        argv += ["--trajectory", _trajectory_file(rng, corpus, folder)]
    elif rng.random() < 0.2:
        argv.append("--trajectory")  # the build's trajectory beside the map
    return argv


def render_output(argv: list[str]) -> str:
    """The picture a render command writes (``-o``, else ``PREFIX.render.png`` beside MAP)."""
    if "-o" in argv:
        return argv[argv.index("-o") + 1]
    stem = argv[1].rsplit(".", 1)[0]
    return f"{stem}.render.png"


def _query_argv(rng: random.Random, folder: Path, map_arg: str) -> tuple[list[str], dict]:
    odd = rng.random() < 0.5
    coords = []
    for _ in range(rng.choice((1, 1, 2, 5))):
        for low, high in ((-8.0, 10.0), (-5.0, 7.0)):
            value = rng.choice(ODD_COORDS) if odd and rng.random() < 0.5 else \
                f"{rng.uniform(low, high):.2f}"
            coords.append(value)
    argv = ["query", "--map", map_arg, *_maybe(rng, 0.5, "--json")]
    extra: dict = {"points": None if odd else len(coords) // 2}
    if rng.random() < 0.2:
        lines = [rng.choice((" ".join(coords[:2]), "1.5,2", "# comment", "", "1 2 3", "\x00",
                             "1e308 1e308", "nan 0", "\udcff\udcfe"))
                 for _ in range(rng.choice((1, 3, 10_000)))]
        if rng.random() < 0.2:
            lines.insert(rng.randrange(len(lines)), "9" * 300_000)
        text = "\n".join(lines) + "\n"  # invalid UTF-8 where a line holds a lone surrogate
        (folder / "in" / "points.txt").write_bytes(text.encode("utf-8", "surrogateescape"))
        return [*argv, "--stdin"], {"stdin": "in/points.txt"}
    if rng.random() < 0.5:
        return [*argv, "--", *coords], extra
    return ["query", *coords, *argv[1:]], extra


def _build_prefix(argv: list[str]) -> str:
    """The prefix a build writes: ``-o`` without a map suffix (``map`` by default)."""
    prefix = argv[argv.index("-o") + 1] if "-o" in argv else "map"
    for suffix in (".yaml", ".pgm", ".png", ".npy"):
        if prefix.lower().endswith(suffix) and len(Path(prefix).name) > len(suffix):
            return prefix[: -len(suffix)]
    return prefix


def _maybe(rng: random.Random, probability: float, *words: str) -> list[str]:
    """``words`` with the given probability, else nothing (always draws one number)."""
    return list(words) if rng.random() < probability else []
