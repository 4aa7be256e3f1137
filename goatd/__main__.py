import sys

from goatd.cli import main

sys.exit(main())
