import sys

from mbpaac.cli import main

sys.exit(main())
