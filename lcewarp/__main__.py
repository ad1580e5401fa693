import sys

from lcewarp.cli import main

sys.exit(main())
