"""``python -m hopper_common.testing [--] COMMAND [ARG...]``: COMMAND on a claimed test domain id."""

import sys

from hopper_common.testing.domains import main

sys.exit(main())
