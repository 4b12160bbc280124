import sys

from vio_gym.cli import main

sys.exit(main())
