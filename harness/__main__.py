"""``python -m harness``: the command line (:mod:`harness.cli`)."""
import sys

from harness.cli import cli

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(cli())
