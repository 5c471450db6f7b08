"""`python -m coordinator ARGS` = `nashteam coordinator ARGS`."""

import sys

from shared.cli import main

if __name__ == "__main__":
    sys.exit(main(["coordinator", *sys.argv[1:]]))
