"""The markdown report and its figures, built from a results file alone."""
