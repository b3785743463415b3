import sys

from mjx_quad.cli import main

sys.exit(main())
