#!/usr/bin/env python3
"""Entry point: `mpirun -n 2 python3 run.py [SCENE.toml] [--set section.key=value ...] [--out DIR]`."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from impact_fenicsx.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
