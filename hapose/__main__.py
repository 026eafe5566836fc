"""``python -m hapose``: the command line, as torchrun starts it (``torchrun -m hapose train ...``)."""

from hapose.cli.app import main

if __name__ == "__main__":
    main()
