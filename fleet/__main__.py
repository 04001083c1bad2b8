"""`python -m fleet` is the `fleet` console script."""

from fleet.cli import main

main()
