"""The log-odds sidecar: lossless, small, and older plain sidecars still read."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from gridmap_cli.core.evidence import Evidence
from gridmap_cli.errors import InputError
from gridmap_cli.maps.npy import encode_sidecar, read_sidecar


def sparse_map(shape=(300, 400), seed=3):
    """Mostly unknown, observed cells holding a few hundred distinct clamped values."""
    rng = np.random.default_rng(seed)
    values = np.full(shape, np.nan, dtype=np.float32)
    levels = np.float32(-1.99) + np.float32(0.05) * rng.integers(0, 120, 300).astype(np.float32)
    rows = slice(shape[0] // 4, shape[0] // 2)
    values[rows] = levels[rng.integers(0, levels.size, values[rows].shape)]
    values[rows][:, ::3] = np.float32(-1.9924302)  # saturated free space, in runs
    return values


def test_values_round_trip_exactly_and_compress(tmp_path) -> None:
    values = sparse_map()
    path = tmp_path / "m.logodds.npz"
    path.write_bytes(encode_sidecar(values, values.shape))
    assert path.stat().st_size < 0.5 * values.size  # vs 4 bytes a cell raw
    got = read_sidecar(path, values.shape)
    assert got.evidence is None
    assert np.array_equal(got.log_odds.view(np.uint32), values.view(np.uint32))
    with np.load(path) as members:  # plain numpy reads it too
        assert int(members["version"]) == 2
        assert np.array_equal(members["log_odds"], values, equal_nan=True)


def test_composed_updates_round_trip(tmp_path) -> None:
    values = sparse_map()
    evidence = Evidence.from_log_odds(values, -2.0, 6.0)
    path = tmp_path / "m.logodds.npz"
    path.write_bytes(encode_sidecar(values, values.shape, evidence))
    got = read_sidecar(path, values.shape)
    assert got.evidence is not None
    for mine, theirs in zip(got.evidence.channels(), evidence.channels(), strict=True):
        assert np.array_equal(mine, theirs)
    assert np.array_equal(got.log_odds, values, equal_nan=True)


def test_an_older_plain_sidecar_still_reads(tmp_path) -> None:
    values = sparse_map()
    path = tmp_path / "m.logodds.npy"
    np.save(path, values)
    assert np.array_equal(read_sidecar(path, values.shape).log_odds, values, equal_nan=True)


def test_a_header_claiming_a_huge_array_is_refused_before_reading(tmp_path) -> None:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_2_0(
        buffer, {"descr": "<f4", "fortran_order": False, "shape": (2**31, 2**31)})
    with zipfile.ZipFile(tmp_path / "m.logodds.npz", "w") as zf:
        zf.writestr("log_odds.npy", buffer.getvalue() + b"\0" * 16)
    with pytest.raises(InputError, match=r"shape \(3, 4\) expected"):
        read_sidecar(tmp_path / "m.logodds.npz", (3, 4))


@pytest.mark.parametrize("content", [b"", b"PK\3\4 not a zip", b"\x93NUMPY garbage"])
def test_damaged_sidecars_are_input_errors(tmp_path, content) -> None:
    path = tmp_path / "m.logodds.npz"
    path.write_bytes(content)
    with pytest.raises(InputError, match=r"m\.logodds\.npz"):
        read_sidecar(path, (3, 4))


def test_a_sidecar_with_damaged_compressed_data_is_an_input_error(tmp_path):
    """Found by the fuzzer: flipped bits inside a deflated member raised zlib.error."""
    data = bytearray(encode_sidecar(np.linspace(-2, 2, 600, dtype=np.float32).reshape(20, 30),
                                    (20, 30)))
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as zf:
        info = zf.getinfo("log_odds.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 8
    for i in range(start, start + 16):
        data[i] ^= 0xFF
    path = tmp_path / "m.logodds.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"m\.logodds\.npz"):
        read_sidecar(path, (20, 30))
