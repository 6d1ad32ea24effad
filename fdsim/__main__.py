"""``python -m fdsim``: the command line."""
from fdsim.cli import console

if __name__ == "__main__":
    console()
