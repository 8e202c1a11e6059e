"""Readers: one module per log format, all behind :class:`~gridmap_cli.readers.base.LogReader`.

Use :func:`~gridmap_cli.readers.registry.open_log` to open a log by path; it detects the
format (or takes ``--format``) and imports the format's module only then, so heavy
dependencies (rosbags, mcap) load only for the logs that need them.
"""
