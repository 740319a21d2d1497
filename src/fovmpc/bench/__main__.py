"""``python -m fovmpc.bench``: the same as ``fovmpc bench``."""

import sys

from . import main

sys.exit(main())
