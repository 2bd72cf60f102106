"""``python -m gimbal_gym.cli``: the ``gimbal-gym`` console script."""

import sys

from gimbal_gym.cli.main import main

sys.exit(main())
