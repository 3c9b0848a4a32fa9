"""The command line, one module per command group; ``python -m cdfbench`` runs it."""
