import sys

from landing_target.cli.main import main

sys.exit(main())
