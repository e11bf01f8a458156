"""`python -m deploy` is the same as the `smartswarm` command."""
import sys

from deploy.cli import main

sys.exit(main())
