"""``python -m asrl.cli``: the ``asrl`` command."""

from asrl.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
