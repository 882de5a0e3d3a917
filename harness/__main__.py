import sys

from el_harness.cli import main

sys.exit(main())
