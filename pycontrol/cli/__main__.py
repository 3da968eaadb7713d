"""``python -m pycontrol.cli``: the same as the ``pycontrol`` console script."""

import sys

from pycontrol.cli import main

sys.exit(main())
