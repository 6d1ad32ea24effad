"""The command line: a thin layer over the library.

Importing this package loads no numerical module: :func:`console` handles
SIGINT and SIGTERM before those load.
"""
from fdsim.cli.main import main


def console() -> None:
    """The ``fdsim`` executable and ``python -m fdsim``.  A Ctrl-C or SIGTERM at
    any moment, the imports included, ends with one line on stderr and exit
    status 130 or 143."""
    import sys

    from fdsim import _signals

    _signals.install()
    try:
        code = main()
    except KeyboardInterrupt as exc:
        print(f"fdsim: interrupted ({type(exc).__name__ if not hasattr(exc, 'signum') else exc}); "
              f"existing results are unchanged", file=sys.stderr)
        code = _signals.exit_code(exc)
    sys.exit(code)


__all__ = ["console", "main"]
