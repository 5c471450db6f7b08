"""`python -m worldsim`: the same as `nashteam worldsim`."""

import sys

from shared.cli import main

if __name__ == "__main__":
    sys.exit(main(["worldsim", *sys.argv[1:]]))
