import sys

from shared.cli import main

sys.exit(main(["agent", *sys.argv[1:]]))
