"""python -m pycoupling: the command line (pycoupling.cli)."""
import sys

from .cli import main

sys.exit(main())
