import sys

from hetmarl.cli import main

sys.exit(main())
