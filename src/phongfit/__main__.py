"""`python -m phongfit` and the `phongfit` command: `_cli.main`, and a Ctrl-C while its modules
load ending the command as one during the work does."""

import sys


def run() -> int:
    try:
        from ._cli import main
    except KeyboardInterrupt:
        print("phongfit: interrupted; nothing was written", file=sys.stderr)
        return 130
    return main()


if __name__ == "__main__":
    sys.exit(run())
