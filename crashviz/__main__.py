import sys

from crashviz.cli.main import main

sys.exit(main())
