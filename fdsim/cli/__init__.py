"""The command line: a thin layer over the library."""
from fdsim.cli.main import main

__all__ = ["main"]
