"""The command line: a thin layer over the library.

Importing this package loads nothing else: :func:`console` handles SIGINT and
SIGTERM before the numerical modules load.
"""


def console() -> None:
    """The ``fdsim`` executable and ``python -m fdsim``.  A Ctrl-C or SIGTERM at
    any moment, the imports included, ends with one line on stderr and exit
    status 130 or 143."""
    import sys

    from fdsim import _signals

    _signals.install()
    try:
        from fdsim.cli.main import main as _main

        code = _main()
    except KeyboardInterrupt as exc:
        print(f"fdsim: interrupted ({type(exc).__name__ if not hasattr(exc, 'signum') else exc}); "
              f"existing results are unchanged", file=sys.stderr)
        code = _signals.exit_code(exc)
    sys.exit(code)


def main(argv=None) -> int:
    """:func:`fdsim.cli.main.main`, imported on first use."""
    from fdsim.cli.main import main as _main

    return _main(argv)


__all__ = ["console", "main"]
