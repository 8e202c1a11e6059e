"""``python -m gridmap_cli``: the same as the ``gridmap`` command."""

from gridmap_cli.cli.entry import main

if __name__ == "__main__":
    main()
