import sys

from flynerf.cli import main

sys.exit(main())
