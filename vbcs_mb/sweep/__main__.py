"""``python -m vbcs_mb.sweep``: ``vbcs sweep`` without the CLI plugin, ``--bench``, ``--plot DIR``."""

import sys

from vbcs_mb.cli.sweep import main  # an entry point: above the CLI, imported by nothing

if __name__ == "__main__":
    sys.exit(main())
