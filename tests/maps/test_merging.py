"""``maps.merging``: what merge_maps refuses before it reads a map."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridmap_cli.errors import ParameterError
from gridmap_cli.maps.merging import merge_maps


@pytest.mark.parametrize(("clamp", "fragment"), [
    ((0.6, 0.4), "--clamp: clamp_min must be a probability in the open interval (0, 0.5), "
                 "got 0.6"),
    ((0.12, 0.5), "--clamp: clamp_max must be a probability in the open interval (0.5, 1), "
                  "got 0.5"),
])
def test_a_clamp_no_build_can_have_is_refused_naming_the_option(
    tmp_path: Path, clamp: tuple[float, float], fragment: str
) -> None:
    """Once, ``merge --clamp 0.6,0.4`` merged silently with an inverted clamp."""
    with pytest.raises(ParameterError) as err:
        merge_maps([tmp_path / "a.yaml", tmp_path / "b.yaml"], clamp)  # checked before reading
    assert str(err.value).startswith(fragment)
