"""The progress line: what it says (percent, counts, time left, stages) and where it draws."""

from __future__ import annotations

import io

from gridmap_cli.cli.progress import ProgressLine
from gridmap_cli.mapping.settings import BuildStats
from gridmap_cli.readers.base import ReadProgress


def stats(read: ReadProgress | None, **fields: object) -> BuildStats:
    values = {"log_name": "run.bag", "log_number": 1, "log_count": 1, "scans_used": 128,
              **fields}
    result = BuildStats(**values)  # type: ignore[arg-type]
    result.read = read
    return result


def test_messages_with_a_total_give_percent_and_time_left() -> None:
    line = ProgressLine(enabled=False)
    line.update(stats(ReadProgress(300, 600, "messages")))
    # half read after 2 s: 2 s left at that rate
    assert line.text(now=line.started + 2.0) == (
        "  run.bag, 50% (300/600 messages), 128 scans used, 2.0 s, about 2 s left"
    )


def test_bytes_of_a_text_log_in_megabytes() -> None:
    line = ProgressLine(enabled=False)
    line.update(stats(ReadProgress(3_100_000, 26_800_000, "bytes")))
    assert line.text(now=line.started + 0.5) == (
        "  run.bag, 12% (3.1/26.8 MB), 128 scans used, 0.5 s"  # too early for a time left
    )


def test_without_a_total_only_what_was_done() -> None:
    line = ProgressLine(enabled=False)
    line.update(stats(ReadProgress(9088, None, "messages"), log_number=2, log_count=3))
    assert line.text(now=line.started + 4.0) == (
        "  run.bag (2/3), 9088 messages, 128 scans used, 4.0 s"
    )
    line.update(stats(None, stage="cropping the map"))
    assert line.text(now=line.started + 4.0) == (
        "  run.bag, cropping the map, 128 scans used, 4.0 s"
    )


def test_a_stage_replaces_the_reading_progress() -> None:
    line = ProgressLine(enabled=False)
    line.update(stats(ReadProgress(600, 600, "messages")))
    line.stage("writing m.* (10 x 10 cells)")
    assert line.text(now=line.started + 3.0) == "  writing m.* (10 x 10 cells)  3.0 s"


def test_a_reader_alone_as_info_reports_it() -> None:
    line = ProgressLine(enabled=False)
    line.read(ReadProgress(5, 20, "messages"))
    assert line.text(now=line.started + 1.0) == "  25% (5/20 messages), 1.0 s, about 3 s left"


def test_drawing_overwrites_one_line_and_clears_it_at_the_end() -> None:
    stream = io.StringIO()
    line = ProgressLine(enabled=False, stream=stream)
    line.update(stats(None))
    line.draw()
    line.draw()
    line.close()
    text = stream.getvalue()
    assert text.count("\r\033[K") == 3  # two redraws and the final clearing
    assert text.endswith("\r\033[K") and "\n" not in text
    assert "run.bag, 128 scans used" in text


def test_disabled_draws_nothing() -> None:
    stream = io.StringIO()
    with ProgressLine(enabled=False, stream=stream) as line:
        line.update(stats(ReadProgress(1, 2, "messages")))
        line.stage("writing")
    assert stream.getvalue() == ""
