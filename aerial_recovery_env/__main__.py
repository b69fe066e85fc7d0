"""``python -m aerial_recovery_env``: the ``aerial-recovery`` command line.

The command line lives at the top of the package chain (``train.cli``); this entry point
only forwards to it, by name, so the environment package itself still depends on nothing
above it.
"""

import importlib
import sys

if __name__ == "__main__":
    sys.exit(importlib.import_module("train.cli").main())
