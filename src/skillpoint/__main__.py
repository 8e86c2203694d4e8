"""``python -m skillpoint``: the `skillpoint` command, through the same entry point as the console script."""

from skillpoint.cli import main

if __name__ == "__main__":
    main()
