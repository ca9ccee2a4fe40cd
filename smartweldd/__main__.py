import sys

from smartweldd.cli import main

sys.exit(main())
