import sys

from telemap.cli import main

sys.exit(main())
