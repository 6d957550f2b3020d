"""``python -m tacbench`` (also what ``torchrun -m tacbench train ...`` runs)."""

from tacbench.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
