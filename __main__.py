import sys

from rths.cli import main

sys.exit(main())
