"""``python -m esrl``: the esrl command line (what a sweep's runs execute from the package)."""
from . import main

main()
